# Alerts on ryolo's own metrics (promtool check rules deploy/prometheus/alerts.yml).
groups:
  - name: ryolo
    rules:
      - alert: RyoloShedding
        # More than 5% of requests refused as overloaded: add replicas or workers.
        expr: |
          sum(rate(ryolo_rejections_total{reason="overloaded"}[5m]))
            / clamp_min(sum(rate(ryolo_requests_total[5m])), 1e-9) > 0.05
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: ryolo refuses more than 5% of requests (queue full)
      - alert: RyoloServerErrors
        expr: |
          sum(rate(ryolo_requests_total{status=~"5..|Internal|Unknown"}[5m])) > 0
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: ryolo answers with server errors
      - alert: RyoloSlowP99
        # The latency budget the load tests use: p99 250 ms.
        expr: |
          histogram_quantile(0.99, sum by (le) (rate(ryolo_request_duration_seconds_bucket{route=~"/v1/detect|Detect"}[5m]))) > 0.25
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: ryolo p99 latency over 250 ms
      - alert: RyoloNoWorkers
        expr: ryolo_workers < 1
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: ryolo has no pipeline worker
