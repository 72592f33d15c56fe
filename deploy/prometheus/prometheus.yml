# Prometheus for a fleet of omnid replicas: scrape every replica's /metrics (omnid-server
# --metrics-listen) and evaluate rules.yml, which sums the per-replica series into fleet figures.
#
# Static targets for a fleet on known hosts; under Kubernetes use the commented pod discovery
# (deploy/k8s/ annotates the pods with prometheus.io/scrape and prometheus.io/port).
# Check with: promtool check config prometheus.yml
global:
  scrape_interval: 5s
  evaluation_interval: 5s

rule_files:
  - rules.yml

scrape_configs:
  - job_name: omnid
    static_configs:
      - targets: ["omnid-0.omnid:9464", "omnid-1.omnid:9464", "omnid-2.omnid:9464"]
  # - job_name: omnid
  #   kubernetes_sd_configs: [{role: pod}]
  #   relabel_configs:
  #     - source_labels: [__meta_kubernetes_pod_annotation_prometheus_io_scrape]
  #       regex: "true"
  #       action: keep
  #     - source_labels: [__address__, __meta_kubernetes_pod_annotation_prometheus_io_port]
  #       regex: '([^:]+)(?::\d+)?;(\d+)'
  #       replacement: '$1:$2'
  #       target_label: __address__
