# The CURVE stack: two API replicas over one Redis session store, behind nginx, with Prometheus
# and Grafana (docs/deploy.md).
#
#   GRAFANA_ADMIN_PASSWORD=... docker compose up --build -d   # refused without the password
#   curl http://127.0.0.1:8080/health/ready     # through nginx, to either replica
#   open http://127.0.0.1:3000                  # Grafana, dashboard "CURVE" (admin / $GRAFANA_ADMIN_PASSWORD)
#
# nginx is on 8080, not 8000: `make serve` (curve serve's default port) may run beside the stack.
#
# Every published port is bound to 127.0.0.1: put a TLS-terminating proxy in front to expose it.
# The replicas publish none (nginx reaches them on the compose network, Prometheus scrapes each
# one). Only settings that differ from their defaults are set here (the defaults are in the
# README's settings table, generated from service/settings.py). CI cannot run this file (no
# engine there); tests/deploy/test_stack_config.py validates it and the configs it mounts.
name: curve

services:
  api:
    build: .
    image: curve-risk:local
    deploy:
      replicas: 2  # any replica serves any frame of any session: the windows are in Redis
    environment:
      CURVE_SESSION_STORE: redis://redis:6379/0
      # CURVE_API_KEYS: "change-me"  # comma-separated; unset = no authentication
    expose:
      - "8000"
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:  # the image's, restated so `docker compose ps` and depends_on see it
      # On the port the service listens on (CURVE_PORT: the image's 8000 unless set here).
      test:
        - CMD
        - python
        - -c
        - import os, urllib.request as r; r.urlopen('http://127.0.0.1:%s/health/ready' % os.environ.get('CURVE_PORT', '8000'), timeout=2)
      interval: 10s
      timeout: 3s
      start_period: 60s
      retries: 3
    init: true  # tini as PID 1 forwards SIGTERM to `curve serve` and reaps children
    read_only: true  # the service writes nothing
    tmpfs:
      - /tmp
    cap_drop:
      - ALL
    security_opt:
      - no-new-privileges:true
    restart: unless-stopped
    # Docker kills a container 10 s after SIGTERM by default; the service drains for
    # CURVE_SHUTDOWN_GRACE_S (30 s), so give it that plus a margin.
    stop_grace_period: 35s

  redis:
    image: redis:7.4-alpine
    # AOF, fsynced at every write (appendfsync always): an acknowledged frame survives a restart.
    # Capacity is Redis's memory (docs/service.md, "Redis"): at maxmemory Redis evicts the least
    # recently used session whole (every session key has a TTL, so volatile-lru takes sessions
    # and nothing else); 512 MB holds about 23,000 full sessions at BENCHMARKS.md's 21.9 KB.
    command:
      - redis-server
      - --appendonly
      - "yes"
      - --appendfsync
      - always
      - --maxmemory
      - 512mb
      - --maxmemory-policy
      - volatile-lru
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 5
    restart: unless-stopped

  nginx:
    image: nginx:1.27-alpine
    # Round robin over every replica, no stickiness (deploy/nginx/nginx.conf).
    volumes:
      - ./deploy/nginx/nginx.conf:/etc/nginx/nginx.conf:ro
    ports:
      - "127.0.0.1:8080:8080"
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8080/nginx/health"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped

  prometheus:
    image: prom/prometheus:v2.55.1
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.path=/prometheus
      - --storage.tsdb.retention.time=15d
    volumes:
      - ./deploy/prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - prometheus-data:/prometheus
    ports:
      - "127.0.0.1:9090:9090"
    depends_on:
      api:
        condition: service_started  # it finds the replicas by DNS, whenever they come
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:9090/-/ready"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped

  grafana:
    image: grafana/grafana:11.3.1
    environment:
      # No default: compose refuses to start the stack until GRAFANA_ADMIN_PASSWORD is set.
      GF_SECURITY_ADMIN_PASSWORD: ${GRAFANA_ADMIN_PASSWORD:?set GRAFANA_ADMIN_PASSWORD to the Grafana admin password}
      GF_USERS_ALLOW_SIGN_UP: "false"
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /etc/grafana/dashboards/curve.json
    volumes:
      - ./deploy/grafana/provisioning:/etc/grafana/provisioning:ro
      - ./deploy/grafana/dashboards:/etc/grafana/dashboards:ro
      - grafana-data:/var/lib/grafana
    ports:
      - "127.0.0.1:3000:3000"
    depends_on:
      prometheus:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:3000/api/health"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped

volumes:
  redis-data:
  prometheus-data:
  grafana-data:
