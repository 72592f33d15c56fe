# stack_bev_gated: stack_bev's two experts (the BEV expert and the mask expert) weighted per request
# by the learned gate config/models/stack_bev_gate (plugin gate_learned; python3 -m
# omnid_train.pipeline stack_bev_gate, on demos under every omnid-sim variant and mask_noise), then the
# sensor-health gate config/models/stack_bev_health. The response's applied_weights are the gate's.
name: stack_bev_gated
experts: [stack_bev, stack_mask_pad]
weights: {stack_bev: 0.5, stack_mask_pad: 0.5}
gates: [stack_bev_gate, stack_bev_health]
sampler: {kind: ddim, steps: 10}
composition: convex
