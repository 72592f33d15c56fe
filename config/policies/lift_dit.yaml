# lift_dit: the diffusion-transformer RGB expert (config/models/lift_rgb_dit: lift_rgb's encoders on
# the adaLN-Zero transformer backbone, docs/training.md "Transformer backbone") composed with the
# U-Net point-cloud expert: experts of two backbones mix per denoising step like any others.
# Weights: lift.yaml's (0.6 RGB, 0.4 point cloud), not swept.
name: lift_dit
experts: [lift_rgb_dit, lift_pc]
weights: {lift_rgb_dit: 0.6, lift_pc: 0.4}
profiles:
  dit_only: {lift_rgb_dit: 1.0}
  pc_only: {lift_pc: 1.0}
sampler: {kind: ddim, steps: 50}
composition: convex
