# The run directories of the Jobs (bench-job.yaml, collect.yaml): one volume, kept when a Job
# is deleted, so the same Job again resumes its run.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: singulate-runs
  labels: {app.kubernetes.io/name: singulate}
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 5Gi}
