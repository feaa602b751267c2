# The Zenoh router every lane and driver joins (compose.yaml's "router", the same command).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: router
  labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: router}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: router}
  template:
    metadata:
      labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: router}
    spec:
      containers:
        - name: router
          image: singulate:latest
          command: ["python", "-m", "singulate.router", "--listen", "tcp/0.0.0.0:7447"]
          ports:
            - {name: zenoh, containerPort: 7447, protocol: TCP}
          resources:
            requests: {cpu: 100m, memory: 64Mi}
            limits: {memory: 256Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: router
  labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: router}
spec:
  selector: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: zenoh, protocol: TCP}
