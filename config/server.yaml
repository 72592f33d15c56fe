# omnid-server configuration. Relative paths resolve against this file's folder.
# Loopback: reachable from this machine only. To serve robots on the network give the address to
# bind (0.0.0.0:50051 for every interface) here or with --listen / --metrics-listen, and see
# docs/hardening.md (TLS, tokens) before you do.
listen: 127.0.0.1:50051
metrics_listen: 127.0.0.1:9464
# Folders searched for libomnid_<plugin>.so; the folder beside the binary (build/plugins) is
# always searched last.
plugin_dirs: [../build/plugins]
model_repository: models
policies: [policies]
experiments: [experiments]      # A/B experiments (config/experiments/<name>.yaml)
# Reported episode outcomes (SQLite, WAL; bandits rebuild from them) are kept outside the checkout:
# in $OMNID_STATE_DIR/outcomes.sqlite when OMNID_STATE_DIR is set, in the file --outcomes names,
# or (neither) in memory until the server stops. An outcomes_db: key here sets a file for good.
batching:
  enabled: true
  max_batch: 64        # rows per expert call
  max_delay_us: 200    # an idle engine waits this long for company
threads:
  preprocess: 2        # validate and decode requests
  encode: 1            # encode and gate joined requests beside the denoising loop (0: on it)
  engine: 1            # threads for one tick's expert calls (dp_native already uses 2 per call)
limits:
  max_request_bytes: 33554432
  max_views: 8
  max_history: 16
  max_inflight: 256
  max_image_side: 4096
  max_sampler_steps: 1000
  drain_timeout_s: 30
