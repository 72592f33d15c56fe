# stack_gated: the stack policy's two camera experts, weighted per request by the learned gate
# config/models/stack_gate (plugin gate_learned, trained by python3 -m omnid_train.pipeline stack_gate on demos
# under every omnid-sim variant). The response's applied_weights are the gate's; weight_source "gate".
# A request's own weights, an experiment arm or (when the gate cannot run) these defaults win.
name: stack_gated
experts: [stack_rgb, stack_pc]
weights: {stack_rgb: 0.5, stack_pc: 0.5}
# The learned gate's weights times the sensor-health gate's (config/models/stack_health): a dead
# camera (blank depth, black or blown-out RGB, a frozen stream) takes its expert out.
gates: [stack_gate, stack_health]
sampler: {kind: ddim, steps: 10}
composition: convex
