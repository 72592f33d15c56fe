# Fleet figures from per-replica omnid series. Each replica counts only what it served, so an
# experiment's arms, a policy's latency and the load are only meaningful summed over replicas.
# Checked by `promtool check rules rules.yml` and `promtool test rules rules_test.yml`
# (scripts/check-deploy.sh), and against live replicas by tests/python/test_prometheus.py.
groups:
  - name: omnid-fleet
    rules:
      # Outcomes reported to any replica, per experiment and arm. A report is counted by the
      # replica that received it and once only (duplicates are not counted), so the sum is exact.
      - record: omnid:experiment_outcomes:sum
        expr: sum by (experiment, arm) (omnid_experiment_outcomes_total)
      - record: omnid:experiment_successes:sum
        expr: sum by (experiment, arm) (omnid_experiment_outcomes_total{outcome="success"})
      - record: omnid:experiment_success_rate:ratio
        expr: omnid:experiment_successes:sum / omnid:experiment_outcomes:sum
      # Requests per second per policy, and their p99 end-to-end latency over 5 minutes.
      - record: omnid:requests:rate5m
        expr: sum by (policy) (rate(omnid_requests_total[5m]))
      - record: omnid:request_latency_seconds:p99_5m
        expr: >
          histogram_quantile(0.99,
            sum by (policy, le) (rate(omnid_request_latency_seconds_bucket{phase="total"}[5m])))
      # Requests accepted and not yet answered, fleet-wide and per replica.
      - record: omnid:inflight_requests:sum
        expr: sum(omnid_inflight_requests)
      - record: instance:omnid_inflight_requests:max
        expr: max by (instance) (omnid_inflight_requests)
  - name: omnid-alerts
    rules:
      - alert: OmnidReplicaDown
        expr: up{job="omnid"} == 0
        for: 30s
        labels: {severity: page}
        annotations:
          summary: "omnid replica {{ $labels.instance }} is not answering /metrics"
      - alert: OmnidSlowChunks
        expr: omnid:request_latency_seconds:p99_5m > 0.1
        for: 2m
        labels: {severity: ticket}
        annotations:
          summary: "p99 latency of policy {{ $labels.policy }} above 100 ms (robots miss deadlines)"
