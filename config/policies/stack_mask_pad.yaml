# stack_mask_pad: the stack mask expert trained on with windows to each demo's last frame
# (config/models/stack_mask_pad; docs/training.md, "--pad-after"), beside the point-cloud expert,
# which reads depth and no colour. A client without masks gets stack_pc alone (the mask expert is
# dropped and the rest renormalized). The default is the mask expert alone: on nominal, 0.9 / 0.1
# stack_pc stacked in 22 of 50 and 0.75 / 0.25 in 16, against 27 alone (the 2000-step export;
# docs/results.md, "stack_mask_pad").
name: stack_mask_pad
experts: [stack_mask_pad, stack_pc]
weights: {stack_mask_pad: 1.0, stack_pc: 0.0}
profiles:
  mask_only: {stack_mask_pad: 1.0}
  pc_only: {stack_pc: 1.0}
  even: {stack_mask_pad: 0.5, stack_pc: 0.5}
sampler: {kind: ddim, steps: 10}
composition: convex
