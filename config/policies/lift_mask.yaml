# lift_mask: the semantic-mask expert (config/models/lift_mask: front and wrist RGB with the cube's
# mask as an input channel, warm-started from lift_rgb; docs/training.md, "Mask experts") in
# lift_rgb's place in the lift policy, with the same weights (0.6 mask / RGB, 0.4 point cloud).
# A client without masks gets lift_pc alone (the mask expert is dropped and the rest renormalized).
name: lift_mask
experts: [lift_mask, lift_pc]
weights: {lift_mask: 0.6, lift_pc: 0.4}
profiles:
  mask_only: {lift_mask: 1.0}
  pc_only: {lift_pc: 1.0}
sampler: {kind: ddim, steps: 50}
composition: convex
