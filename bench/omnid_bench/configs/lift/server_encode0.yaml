# Variant of server.yaml for the engine-stage comparison in docs/performance.md (encode0).
# omnid-bench on the trained lift experts (config/models/lift_state, lift_pc, lift_rgb, written by
# python3 -m omnid_train.pipeline). Policies with 1, 2 and 3 experts, for cost against expert count.
# Relative paths resolve against this file's folder; batching as config/server.yaml.
listen: 127.0.0.1:0
metrics_listen: 127.0.0.1:0
plugin_dirs: []
model_repository: ../../../../config/models
policies: [policies/lift1.yaml, policies/lift2.yaml, policies/lift3.yaml]
batching: {enabled: true, max_batch: 64, max_delay_us: 200}
threads: {preprocess: 2, encode: 0, engine: 1}
limits: {max_inflight: 256}
