# The lanes: one pod per lane, each pod one whole stack (a container per role, the command of
# compose.yaml's service of that role). replicas = lanes. A pod's lane namespace comes from its
# ordinal: pod lane-3 serves singulate-lane3 (singulate/lanes.py), so `singulate bench --lanes
# auto` (bench-job.yaml) finds every pod that is up. Resources: each role's peak memory measured
# here over exp4 trials, with room (docs/deployment.md, "A cluster").
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: lane
  labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: lane}
spec:
  serviceName: lane
  replicas: 3
  podManagementPolicy: Parallel        # lanes do not wait for each other
  selector:
    matchLabels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: lane}
  template:
    metadata:
      labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: lane}
    spec:
      volumes:
        - name: tls                     # docs/deployment.md, "Several hosts": ca.pem, ROLE.pem, ROLE.key
          secret: {secretName: singulate-tls, optional: true}
      containers:
        - name: simrobot
          image: singulate:latest
          command: ["python", "-m", "services.simrobot"]
          env:
            - name: LANE_INDEX
              valueFrom: {fieldRef: {fieldPath: "metadata.labels['apps.kubernetes.io/pod-index']"}}
            - {name: SINGULATE_NAMESPACE, value: "singulate-lane$(LANE_INDEX)"}
            - {name: SINGULATE_ZENOH_MODE, value: client}
            - {name: SINGULATE_ZENOH_CONNECT, value: "tcp/router:7447"}
          volumeMounts:
            - {name: tls, mountPath: /tls, readOnly: true}
          resources:
            requests: {cpu: "1", memory: 768Mi}
            limits: {memory: 1536Mi}
        - name: perception
          image: singulate:latest
          command: ["python", "-m", "services.perception"]
          env:
            - name: LANE_INDEX
              valueFrom: {fieldRef: {fieldPath: "metadata.labels['apps.kubernetes.io/pod-index']"}}
            - {name: SINGULATE_NAMESPACE, value: "singulate-lane$(LANE_INDEX)"}
            - {name: SINGULATE_ZENOH_MODE, value: client}
            - {name: SINGULATE_ZENOH_CONNECT, value: "tcp/router:7447"}
          volumeMounts:
            - {name: tls, mountPath: /tls, readOnly: true}
          resources:
            requests: {cpu: "250m", memory: 320Mi}
            limits: {memory: 1Gi}
        - name: planner
          image: singulate:latest
          command: ["python", "-m", "services.planner"]
          env:
            - name: LANE_INDEX
              valueFrom: {fieldRef: {fieldPath: "metadata.labels['apps.kubernetes.io/pod-index']"}}
            - {name: SINGULATE_NAMESPACE, value: "singulate-lane$(LANE_INDEX)"}
            - {name: SINGULATE_ZENOH_MODE, value: client}
            - {name: SINGULATE_ZENOH_CONNECT, value: "tcp/router:7447"}
          volumeMounts:
            - {name: tls, mountPath: /tls, readOnly: true}
          resources:
            requests: {cpu: "250m", memory: 320Mi}
            limits: {memory: 1Gi}
        - name: ranker
          image: singulate:latest
          command: ["python", "-m", "services.ranker"]
          env:
            - name: LANE_INDEX
              valueFrom: {fieldRef: {fieldPath: "metadata.labels['apps.kubernetes.io/pod-index']"}}
            - {name: SINGULATE_NAMESPACE, value: "singulate-lane$(LANE_INDEX)"}
            - {name: SINGULATE_ZENOH_MODE, value: client}
            - {name: SINGULATE_ZENOH_CONNECT, value: "tcp/router:7447"}
            - {name: SINGULATE_RANKER, value: cnn}
            - {name: SINGULATE_RANKER_WEIGHTS, value: ""}
          volumeMounts:
            - {name: tls, mountPath: /tls, readOnly: true}
          resources:
            requests: {cpu: "500m", memory: 640Mi}
            limits: {memory: 1Gi}
        - name: orchestrator
          image: singulate:latest
          command: ["python", "-m", "services.orchestrator"]
          env:
            - name: LANE_INDEX
              valueFrom: {fieldRef: {fieldPath: "metadata.labels['apps.kubernetes.io/pod-index']"}}
            - {name: SINGULATE_NAMESPACE, value: "singulate-lane$(LANE_INDEX)"}
            - {name: SINGULATE_ZENOH_MODE, value: client}
            - {name: SINGULATE_ZENOH_CONNECT, value: "tcp/router:7447"}
          volumeMounts:
            - {name: tls, mountPath: /tls, readOnly: true}
          resources:
            requests: {cpu: "100m", memory: 256Mi}
            limits: {memory: 512Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: lane
  labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: lane}
spec:
  clusterIP: None                       # the StatefulSet's governing service: no traffic comes in
  selector: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: lane}
