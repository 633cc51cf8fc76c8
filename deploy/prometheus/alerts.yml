# Alerting rules for an A²-UAV mission (docs/metrics.md).
groups:
  - name: a2uav
    rules:
      - alert: TargetStarving
        # A target that had traffic accomplishes nothing for a minute (one
        # whose tasks all die before the edge shows under the agents' drops).
        expr: rate(a2uav_target_tasks_delivered_total[1m]) > 0 and rate(a2uav_target_tasks_accomplished_total[1m]) == 0
        for: 1m
        labels: {severity: warning}
        annotations:
          summary: "target {{ $labels.target }} delivers tasks but accomplishes none"
      - alert: TasksExpiring
        # More than a quarter of the tasks that reach the edge miss Δ.
        expr: rate(a2uav_tasks_expired_total[1m]) / rate(a2uav_tasks_delivered_total[1m]) > 0.25
        for: 30s
        labels: {severity: warning}
        annotations:
          summary: "{{ $value | humanizePercentage }} of delivered tasks are past their deadline"
      - alert: EdgeQueueFull
        expr: a2uav_edge_queue_depth > 0.8 * a2uav_edge_queue_capacity
        for: 15s
        labels: {severity: critical}
        annotations:
          summary: "the edge's inference queue is over 80% full: it falls behind its fleet"
      - alert: AgentDown
        expr: up{job="a2uav-agents"} == 0
        for: 10s
        labels: {severity: critical}
        annotations:
          summary: "UAV agent {{ $labels.instance }} does not answer scrapes"
      - alert: RefusedConnections
        expr: increase(a2uav_refusals_total[5m]) > 0
        labels: {severity: warning}
        annotations:
          summary: "the edge refused {{ $value }} TLS/QUIC connections ({{ $labels.reason }})"
