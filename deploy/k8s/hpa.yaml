# Pods follow CPU: 70 % of the 1-core request on average (about 295 frames/s a pod at the
# measured 2.375 ms a frame). Needs the resource metrics API (metrics-server).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: curve-risk
  labels:
    app.kubernetes.io/name: curve-risk
    app.kubernetes.io/component: api
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: curve-risk
  minReplicas: 3
  # One Redis instance tops out near 2,717 frames/s (BENCHMARKS.md, capacity model): about 9
  # pods' worth. More pods need Redis Cluster, which the service does not speak yet.
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - type: Percent
          value: 25
          periodSeconds: 60
