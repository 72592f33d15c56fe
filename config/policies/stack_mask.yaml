# stack_mask: the semantic-mask expert (config/models/stack_mask: front and wrist RGB with the red
# cube's and the blue block's masks as input channels, warm-started from stack_rgb;
# docs/training.md, "Mask experts") beside the point-cloud expert, which reads depth and no colour.
# No weight sweep was run: stack_mask picks the red cube in 25 of 50 nominal episodes but stacks in
# 2, stack_pc in 0 (docs/results.md, "Mask experts"), so there is no composition to tune yet, and the
# default is the mask expert alone. The profiles mix them.
name: stack_mask
experts: [stack_mask, stack_pc]
weights: {stack_mask: 1.0, stack_pc: 0.0}
profiles:
  mask_only: {stack_mask: 1.0}
  pc_only: {stack_pc: 1.0}
  even: {stack_mask: 0.5, stack_pc: 0.5}
sampler: {kind: ddim, steps: 10}
composition: convex
