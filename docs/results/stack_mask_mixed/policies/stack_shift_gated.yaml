# stack_shift_gated: stack_shift's two experts weighted per request by the learned gate
# config/models/stack_shift_gate (python3 -m omnid_train.pipeline stack_shift_gate, on demos under
# every omnid-sim variant and mask_noise), so that the nominal expert leads where the scene looks
# as in its demos and the shift-robust one where it does not. The response's applied_weights are
# the gate's; weight_source "gate". Not shipped (docs/results.md, "stack_mask_mixed_drop to 12000
# steps": the gate gave stack_mask_mixed_drop 0.97-1.0 of the weight); serve it with
# omnid_train.cells --policy-file after training the gate.
name: stack_shift_gated
experts: [stack_mask_pad, stack_mask_mixed_drop]
weights: {stack_mask_pad: 0.5, stack_mask_mixed_drop: 0.5}
gates: [stack_shift_gate]
sampler: {kind: ddim, steps: 10}
composition: convex
