# omnid-bench smoke configuration: the two Gaussian reference experts (policy gab).
# Relative paths resolve against this file's folder.
listen: 127.0.0.1:0
metrics_listen: 127.0.0.1:0
plugin_dirs: []
model_repository: ../../../../config/models
policies: [../../../../config/policies/gab.yaml]
batching: {enabled: true, max_batch: 64, max_delay_us: 200}
threads: {preprocess: 2}
