apiVersion: 1
providers:
  - name: ryolo
    type: file
    disableDeletion: true
    options:
      path: /var/lib/grafana/dashboards
