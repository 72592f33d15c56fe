# omnid-bench on the shipped lift_state expert alone (policy lift1), usable before lift_pc and
# lift_rgb are in config/models. Relative paths resolve against this file's folder.
listen: 127.0.0.1:0
metrics_listen: 127.0.0.1:0
plugin_dirs: []
model_repository: ../../../../config/models
policies: [../lift/policies/lift1.yaml]
batching: {enabled: true, max_batch: 64, max_delay_us: 200}
threads: {preprocess: 2}
