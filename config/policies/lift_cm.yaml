# lift_cm: the consistency students of the lift experts (config/models/lift_pc_cm, lift_rgb_cm,
# distilled from the EDM teachers lift_pc_edm / lift_rgb_edm, python3 -m omnid_train.pipeline), composed
# with lift's weights in their shared denoised estimate; 2 consistency steps (docs/results.md,
# "Few-step experts"). The students keep their parents' encoders, so their names are the parents'.
name: lift_cm
experts:
  - {name: lift_rgb, model: lift_rgb_cm}
  - {name: lift_pc, model: lift_pc_cm}
weights: {lift_pc: 0.4, lift_rgb: 0.6}
sampler: {kind: consistency, steps: 2}
composition: convex
