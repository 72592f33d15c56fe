# The model repository (config/models/<name>/{model.yaml, weights}), filled once by the team
# (kubectl cp, or a job that copies a release) and mounted read-only by every replica.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: omnid-models
  labels: {app.kubernetes.io/name: omnid}
spec:
  accessModes: [ReadOnlyMany]
  resources:
    requests:
      storage: 1Gi
