# One bench spread over every lane alive (a Job: it ends when the run ends; the same Job again
# resumes the run in the volume of runs-volume.yaml). Change the command's arguments for another run.
apiVersion: batch/v1
kind: Job
metadata:
  name: bench
  labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: bench}
spec:
  backoffLimit: 2
  template:
    metadata:
      labels: {app.kubernetes.io/name: singulate, app.kubernetes.io/component: bench}
    spec:
      restartPolicy: OnFailure
      volumes:
        - name: runs
          persistentVolumeClaim: {claimName: singulate-runs}
        - name: tls
          secret: {secretName: singulate-tls, optional: true}
      containers:
        - name: bench
          image: singulate:latest
          command: ["python", "-m", "singulate.cli", "bench", "--experiment", "4", "--lanes", "auto",
                    "--connect", "tcp/router:7447", "--no-recording", "--out", "/runs/exp4"]
          env:
            - {name: SINGULATE_NAMESPACE, value: singulate}
          volumeMounts:
            - {name: runs, mountPath: /runs}
            - {name: tls, mountPath: /tls, readOnly: true}
          resources:
            requests: {cpu: 100m, memory: 256Mi}
            limits: {memory: 1Gi}
