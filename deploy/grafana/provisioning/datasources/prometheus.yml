# Grafana's Prometheus datasource, provisioned at start-up. The fixed uid is the one the
# dashboard (deploy/grafana/dashboards/curve.json) names, so it needs no import-time choice.
apiVersion: 1

datasources:
  - name: Prometheus
    uid: prometheus
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
    editable: false
    jsonData:
      # The curve job's scrape interval (deploy/prometheus/prometheus.yml): $__rate_interval is
      # then at least 4 scrapes, so rate() always has samples to work on.
      timeInterval: 5s
