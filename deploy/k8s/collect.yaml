# A dense collection over lanes (`singulate collect --lanes auto`): its own lanes, each pod one
# whole stack and its privileged labeller (compose.yaml's `labeller`, as `singulate up --labeller`
# starts it), so every pod labels its own frames with its own cores. The lanes run the policy the
# collection asks for (the cnn with convex-g8-ownm here: change both the ranker's weights and
# the Job's --weights) under singulate-collect-lane<i>, apart from the bench's lanes (lanes.yaml).
# The Job writes the data directory into the volume of runs-volume.yaml; the same Job again
# continues it. Sizes: lanes.yaml's, the labeller's as simrobot's (it runs the same physics).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: collect-lane
  labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: collect-lane}
spec:
  serviceName: collect-lane
  replicas: 3
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: collect-lane}
  template:
    metadata:
      labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: collect-lane}
    spec:
      volumes:
      - name: tls
        secret: {secretName: singulate-tls, optional: true}
      containers:
      - name: simrobot
        image: singulate:latest
        command: [python, -m, services.simrobot]
        env:
        - name: LANE_INDEX
          valueFrom:
            fieldRef: {fieldPath: 'metadata.labels[''apps.kubernetes.io/pod-index'']'}
        - {name: SINGULATE_NAMESPACE, value: singulate-collect-lane$(LANE_INDEX)}
        - {name: SINGULATE_ZENOH_MODE, value: client}
        - {name: SINGULATE_ZENOH_CONNECT, value: 'tcp/router:7447'}
        volumeMounts:
        - {name: tls, mountPath: /tls, readOnly: true}
        resources:
          requests: {cpu: '1', memory: 768Mi}
          limits: {memory: 1536Mi}
      - name: perception
        image: singulate:latest
        command: [python, -m, services.perception]
        env:
        - name: LANE_INDEX
          valueFrom:
            fieldRef: {fieldPath: 'metadata.labels[''apps.kubernetes.io/pod-index'']'}
        - {name: SINGULATE_NAMESPACE, value: singulate-collect-lane$(LANE_INDEX)}
        - {name: SINGULATE_ZENOH_MODE, value: client}
        - {name: SINGULATE_ZENOH_CONNECT, value: 'tcp/router:7447'}
        volumeMounts:
        - {name: tls, mountPath: /tls, readOnly: true}
        resources:
          requests: {cpu: 250m, memory: 320Mi}
          limits: {memory: 1Gi}
      - name: planner
        image: singulate:latest
        command: [python, -m, services.planner]
        env:
        - name: LANE_INDEX
          valueFrom:
            fieldRef: {fieldPath: 'metadata.labels[''apps.kubernetes.io/pod-index'']'}
        - {name: SINGULATE_NAMESPACE, value: singulate-collect-lane$(LANE_INDEX)}
        - {name: SINGULATE_ZENOH_MODE, value: client}
        - {name: SINGULATE_ZENOH_CONNECT, value: 'tcp/router:7447'}
        volumeMounts:
        - {name: tls, mountPath: /tls, readOnly: true}
        resources:
          requests: {cpu: 250m, memory: 320Mi}
          limits: {memory: 1Gi}
      - name: ranker
        image: singulate:latest
        command: [python, -m, services.ranker]
        env:
        - name: LANE_INDEX
          valueFrom:
            fieldRef: {fieldPath: 'metadata.labels[''apps.kubernetes.io/pod-index'']'}
        - {name: SINGULATE_NAMESPACE, value: singulate-collect-lane$(LANE_INDEX)}
        - {name: SINGULATE_ZENOH_MODE, value: client}
        - {name: SINGULATE_ZENOH_CONNECT, value: 'tcp/router:7447'}
        - {name: SINGULATE_RANKER, value: cnn}
        - {name: SINGULATE_RANKER_WEIGHTS, value: convex-g8-ownm}
        volumeMounts:
        - {name: tls, mountPath: /tls, readOnly: true}
        resources:
          requests: {cpu: 500m, memory: 640Mi}
          limits: {memory: 1Gi}
      - name: orchestrator
        image: singulate:latest
        command: [python, -m, services.orchestrator]
        env:
        - name: LANE_INDEX
          valueFrom:
            fieldRef: {fieldPath: 'metadata.labels[''apps.kubernetes.io/pod-index'']'}
        - {name: SINGULATE_NAMESPACE, value: singulate-collect-lane$(LANE_INDEX)}
        - {name: SINGULATE_ZENOH_MODE, value: client}
        - {name: SINGULATE_ZENOH_CONNECT, value: 'tcp/router:7447'}
        volumeMounts:
        - {name: tls, mountPath: /tls, readOnly: true}
        resources:
          requests: {cpu: 100m, memory: 256Mi}
          limits: {memory: 512Mi}
      - name: labeller
        image: singulate:latest
        command: [python, -m, privileged.labeller]
        env:
        - name: LANE_INDEX
          valueFrom:
            fieldRef: {fieldPath: 'metadata.labels[''apps.kubernetes.io/pod-index'']'}
        - {name: SINGULATE_NAMESPACE, value: singulate-collect-lane$(LANE_INDEX)}
        - {name: SINGULATE_ZENOH_MODE, value: client}
        - {name: SINGULATE_ZENOH_CONNECT, value: 'tcp/router:7447'}
        volumeMounts:
        - {name: tls, mountPath: /tls, readOnly: true}
        resources:
          requests: {cpu: '1', memory: 768Mi}
          limits: {memory: 2Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: collect-lane
  labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: collect-lane}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: collect-lane}
---
apiVersion: batch/v1
kind: Job
metadata:
  name: collect
  labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: collect}
spec:
  backoffLimit: 2
  template:
    metadata:
      labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: collect}
    spec:
      restartPolicy: OnFailure
      volumes:
      - name: runs
        persistentVolumeClaim: {claimName: singulate-runs}
      - name: tls
        secret: {secretName: singulate-tls, optional: true}
      containers:
      - name: collect
        image: singulate:latest
        command: [python, -m, singulate.cli, collect, --policy, cnn, --weights, convex-g8-ownm, --family, convex,
          --dense, --max-pushes, '4', --positive-threshold, '1e-6', --interactions, '700', --seed, '2', --lanes, auto,
          --connect, 'tcp/router:7447', --namespace, singulate-collect, --out, /runs/data/convex-cluster-2]
        env:
        - {name: SINGULATE_NAMESPACE, value: singulate-collect}
        volumeMounts:
        - {name: runs, mountPath: /runs}
        - {name: tls, mountPath: /tls, readOnly: true}
        resources:
          requests: {cpu: 500m, memory: 512Mi}
          limits: {memory: 2Gi}
