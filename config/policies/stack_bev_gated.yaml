# stack_bev_gated: stack_bev's two experts (the BEV expert and the mask expert) weighted per request
# by the learned gate config/models/stack_bev_gate (plugin gate_learned; OMNID_GATE_NAME=stack_bev_gate
# OMNID_GATE_EXPERTS="stack_mask_pad stack_bev" OMNID_GATE_POLICY=config/policies/stack_bev.yaml
# scripts/train-gates.sh stack, on demos under every omnid-sim variant and mask_noise), then the
# sensor-health gate config/models/stack_bev_health. The response's applied_weights are the gate's.
name: stack_bev_gated
experts: [stack_bev, stack_mask_pad]
weights: {stack_bev: 0.5, stack_mask_pad: 0.5}
gates: [stack_bev_gate, stack_bev_health]
sampler: {kind: ddim, steps: 10}
composition: convex
