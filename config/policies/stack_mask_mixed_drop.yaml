# stack_mask_mixed_drop: the stack mask expert for scenes that do not look like its demos
# (config/models/stack_mask_mixed_drop, issue 35): stack_mask_pad trained on 12000 steps of the
# nominal and the appearance-randomized stack demos together, with colour jitter and 30 % of the
# frames' colours blanked. On seeds 20000-20049 (DDIM 10): 36 / 27 / 33 of 50 on nominal /
# background / object_color, where stack_mask_pad stacks 36 / 2 / 4 (docs/results.md,
# "stack_mask_mixed_drop to 12000 steps"). Without masks the request gets stack_pc alone.
name: stack_mask_mixed_drop
experts: [stack_mask_mixed_drop, stack_pc]
weights: {stack_mask_mixed_drop: 1.0, stack_pc: 0.0}
profiles:
  mask_only: {stack_mask_mixed_drop: 1.0}
  pc_only: {stack_pc: 1.0}
sampler: {kind: ddim, steps: 10}
composition: convex
