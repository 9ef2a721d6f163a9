# An EXAMPLE of the Secret the Deployment reads; no real credentials. Not applied by
# `kubectl apply -f deploy/k8s/` (a subfolder). Create the real one yourself, e.g.
#   kubectl create secret generic curve-risk \
#     --from-literal=session-store='redis://:<password>@<redis-host>:6379/0' \
#     --from-literal=api-keys='<tenant>=<random key>,<tenant>=<random key>'
apiVersion: v1
kind: Secret
metadata:
  name: curve-risk
  labels:
    app.kubernetes.io/name: curve-risk
type: Opaque
stringData:
  # CURVE_SESSION_STORE: one Redis instance (redis:// or rediss://) or a Redis Cluster
  # (redis+cluster:// or rediss+cluster://, any one node; docs/service.md, "Redis").
  session-store: "redis://:REPLACE-WITH-THE-REDIS-PASSWORD@redis.example.internal:6379/0"
  # CURVE_API_KEYS: comma-separated `name=key` entries, one a tenant (the README's settings
  # table, CURVE_API_KEYS); use long random keys, e.g. `openssl rand -hex 32`.
  api-keys: "tenant-a=REPLACE-WITH-A-RANDOM-KEY,tenant-b=REPLACE-WITH-ANOTHER-RANDOM-KEY"
