# stack_health: the sensor-health gate chained after the learned stack_gate in stack_gated
# (plugins/gate_sensor_health; docs/gates.md, "Chained gates and dead sensors"). Each expert's weight
# is multiplied by the worst quality of the sensors it reads, so a dead camera takes its expert out
# whatever the learned gate says. Base weights of 1 leave the learned gate's weights unchanged
# while every sensor is healthy.
plugin: gate_sensor_health
cameras: [front, side, wrist]
image_size: [84, 84]
experts:
  stack_rgb: [front.rgb, wrist.rgb]
  stack_pc: [front.depth, side.depth]
base_weights: {stack_rgb: 1.0, stack_pc: 1.0}
# A stream counts as frozen after 5 identical newest frames in a row (4 s at the policies' 8-step
# chunks): a robot that holds still for under 4 s is not mistaken for a frozen camera.
frozen_after: 5
max_streams: 4096   # robot x camera streams remembered (LRU)
stream_idle_s: 600  # a stream not seen for this long is forgotten
