# promtool test rules rules_test.yml: the fleet rules on synthetic series of two replicas.
rule_files:
  - rules.yml
evaluation_interval: 1m
tests:
  - interval: 1m
    input_series:
      - series: 'omnid_experiment_outcomes_total{instance="r0",experiment="e",arm="a",outcome="success"}'
        values: '0 3 6'
      - series: 'omnid_experiment_outcomes_total{instance="r0",experiment="e",arm="a",outcome="failure"}'
        values: '0 1 2'
      - series: 'omnid_experiment_outcomes_total{instance="r1",experiment="e",arm="a",outcome="success"}'
        values: '0 1 2'
      - series: 'omnid_experiment_outcomes_total{instance="r1",experiment="e",arm="a",outcome="failure"}'
        values: '0 3 6'
      - series: 'omnid_inflight_requests{instance="r0"}'
        values: '2 2 2'
      - series: 'omnid_inflight_requests{instance="r1"}'
        values: '5 5 5'
      - series: 'up{job="omnid",instance="r1"}'
        values: '0x5'
    promql_expr_test:
      - expr: omnid:experiment_outcomes:sum
        eval_time: 2m
        exp_samples:
          - labels: 'omnid:experiment_outcomes:sum{experiment="e",arm="a"}'
            value: 16
      - expr: omnid:experiment_success_rate:ratio
        eval_time: 2m
        exp_samples:
          - labels: 'omnid:experiment_success_rate:ratio{experiment="e",arm="a"}'
            value: 0.5
      - expr: omnid:inflight_requests:sum
        eval_time: 1m
        exp_samples:
          - labels: 'omnid:inflight_requests:sum'
            value: 7
    alert_rule_test:
      - alertname: OmnidReplicaDown
        eval_time: 2m
        exp_alerts:
          - exp_labels: {severity: page, job: omnid, instance: r1}
            exp_annotations:
              summary: "omnid replica r1 is not answering /metrics"
  - interval: 1m
    input_series:
      # 100 requests a minute: 98 under 62.5 ms, 2 between 62.5 and 187.5 ms.
      - series: 'omnid_request_latency_seconds_bucket{instance="r0",policy="p",phase="total",le="0.0625"}'
        values: '0+98x10'
      - series: 'omnid_request_latency_seconds_bucket{instance="r0",policy="p",phase="total",le="0.1875"}'
        values: '0+100x10'
      - series: 'omnid_request_latency_seconds_bucket{instance="r0",policy="p",phase="total",le="+Inf"}'
        values: '0+100x10'
    promql_expr_test:
      - expr: omnid:request_latency_seconds:p99_5m
        eval_time: 10m
        exp_samples:
          - labels: 'omnid:request_latency_seconds:p99_5m{policy="p"}'
            value: 0.125
    alert_rule_test:
      - alertname: OmnidSlowChunks
        eval_time: 10m
        exp_alerts:
          - exp_labels: {severity: ticket, policy: p}
            exp_annotations:
              summary: "p99 latency of policy p above 100 ms (robots miss deadlines)"
