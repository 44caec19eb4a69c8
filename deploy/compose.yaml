# ryolo + Prometheus scraping it + Grafana with the service dashboard.
#   docker compose -f deploy/compose.yaml up --build
# ryolo: http://localhost:8080, gRPC localhost:50051; Prometheus: http://localhost:9090;
# Grafana: http://localhost:3000 (anonymous viewer; dashboard "ryolo"). API key: see
# api-keys.example.
name: ryolo
services:
  ryolo:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: ryolo:latest
    ports:
      - "8080:8080"
      - "50051:50051"
    environment:
      RYOLO_WORKERS: "2"
      RYOLO_QUEUE: "16"
      # Callers send Authorization: Bearer dev-only-key-change-me (metrics stay open for
      # Prometheus).
      RYOLO_API_KEYS_FILE: /etc/ryolo/keys
    volumes:
      - ./api-keys.example:/etc/ryolo/keys:ro
    deploy:
      resources:
        limits:
          cpus: "2"
          memory: 1g
    stop_grace_period: 30s
    restart: unless-stopped

  prometheus:
    image: prom/prometheus:v3.5.0
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.retention.time=7d
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./prometheus/alerts.yml:/etc/prometheus/alerts.yml:ro
    ports:
      - "9090:9090"
    depends_on:
      - ryolo

  grafana:
    image: grafana/grafana:12.1.0
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/dashboards:/var/lib/grafana/dashboards:ro
    ports:
      - "3000:3000"
    depends_on:
      - prometheus
