# The way in: every ready pod behind one ClusterIP, no affinity (any pod serves any frame of any
# session: the windows are in Redis). Put an Ingress or Gateway with TLS in front to expose it.
apiVersion: v1
kind: Service
metadata:
  name: curve-risk
  labels:
    app.kubernetes.io/name: curve-risk
    app.kubernetes.io/component: api
spec:
  type: ClusterIP
  sessionAffinity: None
  selector:
    app.kubernetes.io/name: curve-risk
    app.kubernetes.io/component: api
  ports:
    - name: http
      port: 8000
      targetPort: http
      protocol: TCP
