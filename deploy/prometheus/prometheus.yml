# Prometheus for the CURVE stack (docker-compose.yml): every api replica scraped on its own.
#
# Each replica is one process with its own counters, histograms and drift window, so each must be
# a target (scraping through nginx would sample a random one). dns_sd_configs resolves the compose
# service name `api` through Docker's DNS, which returns one A record per replica, and re-resolves
# it every refresh_interval, so scaled or restarted replicas become targets by themselves; each
# target's `instance` label is the replica's address. The dashboard (deploy/grafana) sums over
# instances where a figure is the stack's, and keeps them apart where it is a replica's.
global:
  scrape_interval: 15s
  evaluation_interval: 15s

scrape_configs:
  - job_name: curve
    metrics_path: /metrics
    scrape_interval: 5s
    scrape_timeout: 3s
    dns_sd_configs:
      - names:
          - api
        type: A
        port: 8000
        refresh_interval: 10s
