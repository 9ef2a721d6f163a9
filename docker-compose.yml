# The CURVE risk service in one container, with the settings SPEC §4 names.
#
#   docker compose up        # then: curl http://127.0.0.1:8000/health/ready
#
# The container installs the checkout it mounts from the serve lock (CPU PyTorch, from PyTorch's
# CPU wheel index) and runs `curve serve`; the shipped checkpoint and the in-process session store
# need nothing else. Only settings that differ from their defaults are set here (the defaults are
# in the README's settings table, generated from service/settings.py).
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
      - >-
        pip install --quiet --extra-index-url https://download.pytorch.org/whl/cpu
        -r requirements/serve.lock && pip install --quiet --no-deps -e . && exec curve serve
    environment:
      CURVE_HOST: 0.0.0.0  # inside the container; the port mapping below stays on loopback
      CURVE_CHECKPOINT: /app/weights/curve-v2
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
    # Docker kills the container 10 s after SIGTERM by default; the service drains for
    # CURVE_SHUTDOWN_GRACE_S (30 s), so give it that plus a margin.
    stop_grace_period: 35s
