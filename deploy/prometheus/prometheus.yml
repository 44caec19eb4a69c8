# Prometheus for deploy/compose.yaml: scrapes ryolo's /metrics.
global:
  scrape_interval: 5s
  evaluation_interval: 15s
rule_files:
  - /etc/prometheus/alerts.yml
scrape_configs:
  - job_name: ryolo
    metrics_path: /metrics
    static_configs:
      - targets: ["ryolo:8080"]
