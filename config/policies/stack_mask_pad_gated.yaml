# stack_mask_pad_gated: stack_mask_pad's two experts weighted per request by the learned gate
# config/models/stack_mask_pad_gate (plugin gate_learned; python3 -m omnid_train.pipeline stack_mask_pad_gate, on demos under every omnid-sim variant and mask_noise). The
# response's applied_weights are the gate's; weight_source "gate".
name: stack_mask_pad_gated
experts: [stack_mask_pad, stack_pc]
weights: {stack_mask_pad: 0.5, stack_pc: 0.5}
# The learned gate's weights times the sensor-health gate's (config/models/stack_mask_pad_health):
# a dead camera (blank depth, black or blown-out RGB, a frozen stream) takes its expert out.
gates: [stack_mask_pad_gate, stack_mask_pad_health]
sampler: {kind: ddim, steps: 10}
composition: convex
