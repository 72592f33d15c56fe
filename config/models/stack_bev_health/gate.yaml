# stack_bev_health: stack_health for stack_bev's experts, chained after the learned stack_bev_gate
# in stack_bev_gated. What follows is stack_health's.
# stack_health: the sensor-health gate chained after the learned stack_gate in stack_gated
# (plugins/gate_sensor_health; docs/hardening.md, "Dead sensors"). Each expert's weight is
# multiplied by the quality of the sensors it reads, so a dead camera moves weight off its expert
# whatever the learned gate says, and an expert whose every sensor is dead is out. Base weights of
# 1 leave the learned gate's weights unchanged while every sensor is healthy.
plugin: gate_sensor_health
cameras: [front, side, wrist]
image_size: [84, 84]
experts:
  stack_bev: [front.rgb, side.rgb, wrist.rgb]
  stack_mask_pad: [front.rgb, wrist.rgb]
base_weights: {stack_bev: 1.0, stack_mask_pad: 1.0}
# An expert keeps the mean quality of the cameras it reads: these experts work on with one of
# their two cameras dead (docs/hardening.md, "Dead sensors": min, which takes an expert out when
# any of its sensors dies, cost 10 to 14 points of closed-loop success there).
expert_quality: mean
# A stream counts as frozen after 5 identical newest frames in a row (4 s at the policies' 8-step
# chunks): a robot that holds still for under 4 s is not mistaken for a frozen camera.
frozen_after: 5
# The frozen-stream memory (one stream per robot and camera) is bounded by server.yaml's
# limits.max_sessions robots (LRU) and limits.session_idle_s; evictions are counted in /metrics as
# omnid_state_evictions_total{what="gate_stream"}. max_streams / stream_idle_s here would tighten it.
