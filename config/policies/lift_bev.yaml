# lift_bev: OmniD's BEV expert (config/models/lift_bev: front, side and wrist RGB fused into one
# bird's-eye-view feature with each frame's intrinsics and extrinsics) composed with the RGB
# expert. No depth expert: the two fail together only where RGB does, so the policy keeps the RGB
# expert's robustness to distractors and depth noise. Weights: docs/results.md, "BEV expert".
name: lift_bev
experts: [lift_bev, lift_rgb]
weights: {lift_bev: 0.5, lift_rgb: 0.5}
profiles:
  bev_only: {lift_bev: 1.0}
  rgb_only: {lift_rgb: 1.0}
sampler: {kind: ddim, steps: 50}
composition: convex
