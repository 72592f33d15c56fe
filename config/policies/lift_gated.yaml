# lift_gated: the lift policy's two camera experts, weighted per request by the learned gate
# config/models/lift_gate (plugin gate_learned, trained by python3 -m omnid_train.pipeline on demos under
# every omnid-sim variant). The response's applied_weights are the gate's; weight_source "gate".
# A request's own weights, an experiment arm or (when the gate cannot run) these defaults win.
name: lift_gated
experts: [lift_rgb, lift_pc]
weights: {lift_rgb: 0.5, lift_pc: 0.5}
# The learned gate's weights times the sensor-health gate's (config/models/lift_health): a dead
# camera (blank depth, black or blown-out RGB, a frozen stream) takes its expert out.
gates: [lift_gate, lift_health]
# 50 DDIM steps: the step count with the best success of the experts alone and composed on nominal
# (5 to 100 steps, seeds 20000-20049, python3 -m omnid_train.cells sampler-steps; docs/results.md).
sampler: {kind: ddim, steps: 50}
composition: convex
