# Dashboards from files: the compose file mounts deploy/grafana/dashboards at this path.
apiVersion: 1

providers:
  - name: curve
    folder: CURVE
    type: file
    disableDeletion: true
    allowUiUpdates: false
    updateIntervalSeconds: 30
    options:
      path: /etc/grafana/dashboards
      foldersFromFilesStructure: false
