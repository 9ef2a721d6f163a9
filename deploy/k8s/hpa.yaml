# Pods follow CPU: 70 % of the 850m request on average (about 190 frames/s a pod at the
# measured 3.125 ms a frame). Needs the resource metrics API (metrics-server).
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
  # One Redis instance tops out near 3,254 frames/s (BENCHMARKS.md, capacity model): about 17
  # pods' worth. Behind a Redis Cluster (redis+cluster://) raise it by that much per master.
  maxReplicas: 18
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
