# The CURVE risk service in one container, with the settings SPEC §4 names.
#
#   docker compose up        # then: curl http://127.0.0.1:8000/health/ready
#
# The container installs the checkout it mounts (CPU PyTorch) and runs `curve serve`; the
# shipped checkpoint weights/curve-v1 and the in-process session store need nothing else.
# Several replicas need a shared session store (CURVE_SESSION_STORE=redis://..., a later issue).
name: curve

services:
  curve:
    image: python:3.11-slim
    working_dir: /app
    volumes:
      - .:/app
    command:
      - sh
      - -c
      - pip install --quiet -c constraints.txt -e . && exec curve serve
    environment:
      CURVE_HOST: 0.0.0.0  # inside the container; the port mapping below stays on loopback
      CURVE_PORT: "8000"
      CURVE_CHECKPOINT: /app/weights/curve-v1
      CURVE_SESSION_STORE: memory
      CURVE_SESSION_TTL_S: "300"
      CURVE_MAX_SESSIONS: "10000"
      CURVE_MAX_DETECTIONS: "128"
      CURVE_MAX_BODY_BYTES: "1048576"
      CURVE_TORCH_THREADS: "1"
      CURVE_QUEUE_MAX_SIZE: "64"
      CURVE_BATCH_MAX_SIZE: "1"
      CURVE_BATCH_MAX_WAIT_MS: "0"
      CURVE_DRIFT_WINDOW: "500"
      # CURVE_API_KEYS: "change-me"  # comma-separated; unset = no authentication
    ports:
      - "127.0.0.1:8000:8000"
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health/ready')
      interval: 10s
      timeout: 3s
      start_period: 120s
      retries: 3
    restart: unless-stopped
