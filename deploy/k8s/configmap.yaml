# server.yaml and the policies and experiments it serves. A change here reaches the pods' files
# within the kubelet's sync period; `kill -HUP 1` in a pod (or the Reload RPC with an admin
# token) swaps the new configuration in without dropping a request, and a bad one is refused
# while the old keeps serving.
apiVersion: v1
kind: ConfigMap
metadata:
  name: omnid-config
  labels: {app.kubernetes.io/name: omnid}
data:
  server.yaml: |
    listen: 0.0.0.0:50051
    metrics_listen: 0.0.0.0:9464
    health_agent_listen: 0.0.0.0:50052
    plugin_dirs: [/usr/lib/omnid/plugins]
    model_repository: /models
    policies: [lift.yaml, lift_gated.yaml]
    experiments: [lift_weights.yaml]
    # Every replica on one database: an episode's arm and outcome are shared, reports agree.
    # The password comes from the environment (PGPASSWORD, from the omnid-postgres Secret).
    outcomes: {backend: postgres, dsn: "host=omnid-postgres port=5432 dbname=omnid user=omnid", refresh_s: 1}
    batching: {enabled: true, max_batch: 64, max_delay_us: 200}
    threads: {preprocess: 2, encode: 1, engine: 1}
    limits:
      max_inflight: 256
      # SIGTERM: NOT_SERVING at once, 5 s more of serving while the endpoints controller and
      # HAProxy take the pod out, then 20 s for in-flight calls. terminationGracePeriodSeconds
      # (deployment.yaml) is 30 > 5 + 20.
      drain_delay_s: 5
      drain_timeout_s: 20
  lift.yaml: |
    name: lift
    experts: [lift_rgb, lift_pc, lift_state]
    weights: {lift_pc: 0.5, lift_rgb: 0.5}
    sampler: {kind: ddim, steps: 50}
    composition: convex
  lift_gated.yaml: |
    name: lift_gated
    experts: [lift_rgb, lift_pc]
    weights: {lift_rgb: 0.5, lift_pc: 0.5}
    gates: [lift_gate, lift_health]   # the learned gate times the sensor-health gate
    sampler: {kind: ddim, steps: 50}
    composition: convex
  lift_weights.yaml: |
    name: lift_weights
    policy: lift
    assignment: per_episode
    mode: thompson
    min_exploration: 0.05
    control: first_guess
    arms:
      first_guess: {weights: {lift_rgb: 0.4, lift_pc: 0.4, lift_state: 0.2}}
      sweep: {weights: {lift_pc: 0.5, lift_rgb: 0.5}}
      state_heavy: {weights: {lift_state: 0.6, lift_pc: 0.2, lift_rgb: 0.2}}
