# lift_dit_cm: the consistency student on the diffusion transformer (config/models/lift_rgb_dit_cm,
# distilled from the EDM transformer teacher lift_rgb_dit_edm, which reads lift_rgb's frozen
# encoder; python3 -m omnid_train.pipeline) composed with the U-Net point-cloud student lift_pc_cm at
# lift's weights, 2 consistency steps: students of two backbones mix their denoised estimates like
# any others (docs/results.md, "Few-step experts"). The RGB student keeps lift_rgb's encoder, so
# its name is the parent's.
name: lift_dit_cm
experts:
  - {name: lift_rgb, model: lift_rgb_dit_cm}
  - {name: lift_pc, model: lift_pc_cm}
weights: {lift_pc: 0.4, lift_rgb: 0.6}
sampler: {kind: consistency, steps: 2}
composition: convex
