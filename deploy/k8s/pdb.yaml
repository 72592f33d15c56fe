# Voluntary disruptions (node drains, upgrades) take at most one replica at a time, so at most a
# third of the robots move at once and the rest keep their sessions.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: omnid
  labels: {app.kubernetes.io/name: omnid}
spec:
  maxUnavailable: 1
  selector:
    matchLabels: {app.kubernetes.io/name: omnid}
