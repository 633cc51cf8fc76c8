# Prometheus scrape configuration for an A²-UAV fleet (docs/metrics.md).
# The edge serves /metrics with `--http ADDR` (TOML `http_addr`), each agent
# the same; every agent's samples carry its UAV id as the `uav` label.
# Run: prometheus --config.file=deploy/prometheus/prometheus.yml
global:
  scrape_interval: 5s        # a task deadline is 0.06-0.5 s; 5 s shows trends, not single tasks
  evaluation_interval: 5s

scrape_configs:
  - job_name: a2uav-edge
    static_configs:
      - targets: ["127.0.0.1:9185"]          # the demo's edge (deploy/demo.sh)
  - job_name: a2uav-agents
    # One target per UAV companion computer; on a mesh, their radio addresses.
    static_configs:
      - targets: ["10.0.0.1:9201", "10.0.0.2:9201", "10.0.0.3:9201", "10.0.0.4:9201"]

rule_files: ["alerts.yml"]
