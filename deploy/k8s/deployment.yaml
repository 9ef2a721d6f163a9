# The CURVE risk service on Kubernetes: `curve serve` (the image built from the repository's
# Dockerfile), one worker per pod, sessions in the Redis named by the Secret `curve-risk`.
# Every value is explained in docs/deploy.md ("Kubernetes"); tests/deploy/test_k8s_manifests.py
# validates this file against the Kubernetes API schemas and checks it against the code.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: curve-risk
  labels:
    app.kubernetes.io/name: curve-risk
    app.kubernetes.io/component: api
spec:
  # No `replicas`: the HorizontalPodAutoscaler (hpa.yaml) owns the count; a value here would
  # reset it on every `kubectl apply`.
  selector:
    matchLabels:
      app.kubernetes.io/name: curve-risk
      app.kubernetes.io/component: api
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 25%
      maxUnavailable: 0  # a new pod is ready before an old one starts draining
  template:
    metadata:
      labels:
        app.kubernetes.io/name: curve-risk
        app.kubernetes.io/component: api
    spec:
      # Service links would inject CURVE_PORT=tcp://... for a Service named `curve`, which the
      # settings (prefix CURVE_) would read as the port. The service needs none of them.
      enableServiceLinks: false
      automountServiceAccountToken: false  # the service never calls the Kubernetes API
      # preStop (5 s) + CURVE_SHUTDOWN_GRACE_S (30 s) + the server's 1 s backstop, plus 9 s for
      # the lifespan shutdown and exit: SIGKILL only after the drain has answered everything.
      terminationGracePeriodSeconds: 45
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001  # the image's `curve` user (Dockerfile: USER 10001:10001)
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: curve-risk
              app.kubernetes.io/component: api
      containers:
        - name: api
          image: curve-risk:0.1.0  # push `docker build -t <registry>/curve-risk:0.1.0 .` and name it here
          imagePullPolicy: IfNotPresent
          # The image's ENTRYPOINT (`curve serve`) and its CURVE_HOST=0.0.0.0, CURVE_PORT=8000,
          # CURVE_CHECKPOINT=/app/weights/curve-v3 apply.
          ports:
            - name: http
              containerPort: 8000
              protocol: TCP
          env:
            - name: CURVE_SESSION_STORE  # redis://[:password@]host:port/db, single instance
              valueFrom:
                secretKeyRef:
                  name: curve-risk
                  key: session-store
            - name: CURVE_API_KEYS  # required: a pod never starts without authentication
              valueFrom:
                secretKeyRef:
                  name: curve-risk
                  key: api-keys
            # Bodies held in memory are at most this many times CURVE_MAX_BODY_BYTES (1 MiB):
            # 256 MiB, inside the memory limit below (the default, 1024, would be 1 GiB).
            - name: CURVE_LIMIT_CONCURRENCY
              value: "256"
            # The defaults, stated because terminationGracePeriodSeconds and preStop are
            # computed from them: change them together.
            - name: CURVE_SHUTDOWN_GRACE_S
              value: "30"
            - name: CURVE_SHUTDOWN_LAME_DUCK_S
              value: "5"
          resources:
            requests:
              cpu: 850m       # 70 % of it (the HPA target) = 190 frames/s at 3.125 ms a frame
              memory: 512Mi   # 296 MB measured after load, with headroom
            limits:
              cpu: "2"        # bursts (start-up, GC) without CFS throttling at the request
              memory: 1Gi     # 296 MB + 256 bodies of 1 MiB, with headroom
          securityContext:
            allowPrivilegeEscalation: false
            privileged: false
            readOnlyRootFilesystem: true  # `curve serve` writes nothing
            capabilities:
              drop: ["ALL"]
          # The checkpoint loads before the port opens (a minute on a busy small CPU): liveness
          # and readiness wait for this one, which allows 180 s.
          startupProbe:
            httpGet:
              path: /health/live
              port: http
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 36
          # Restart only when the inference worker has stopped (503) or the process is stuck;
          # never for Redis, which readiness reports.
          livenessProbe:
            httpGet:
              path: /health/live
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          # Model loaded, session store reachable, not draining.
          readinessProbe:
            httpGet:
              path: /health/ready
              port: http
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          lifecycle:
            # Kubernetes takes a deleted pod out of the Service's endpoints while this runs;
            # SIGTERM comes after it, so routing has stopped by then, and the service's own
            # lame duck (CURVE_SHUTDOWN_LAME_DUCK_S) is a second margin. The sleep action needs
            # no shell in the image (Kubernetes 1.30+).
            preStop:
              sleep:
                seconds: 5
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp  # a writable /tmp on the read-only root, as in docker-compose.yml
          emptyDir:
            sizeLimit: 64Mi
