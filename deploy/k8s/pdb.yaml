# Voluntary disruptions (node drains, upgrades) take at most one pod at a time.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: curve-risk
  labels:
    app.kubernetes.io/name: curve-risk
    app.kubernetes.io/component: api
spec:
  maxUnavailable: 1
  # A pod that is not ready (Redis unreachable, still starting) serves nothing: evicting it
  # costs nothing, and must not block a node drain.
  unhealthyPodEvictionPolicy: AlwaysAllow
  selector:
    matchLabels:
      app.kubernetes.io/name: curve-risk
      app.kubernetes.io/component: api
