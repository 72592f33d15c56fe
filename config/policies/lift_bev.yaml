# lift_bev: OmniD's BEV expert (config/models/lift_bev: front, side and wrist RGB fused into one
# bird's-eye-view feature with each frame's intrinsics and extrinsics) composed with the RGB
# expert. Neither reads depth, so the policy is unaffected by depth noise or a dead depth sensor.
# Weights: the sweep of w_bev in 0.25, 0.5, 0.75
# on nominal, background and camera_shift (seeds 20000-20049; docs/results.md, "BEV expert"):
# 0.25 was best on all three.
name: lift_bev
experts: [lift_bev, lift_rgb]
weights: {lift_bev: 0.25, lift_rgb: 0.75}
profiles:
  bev_only: {lift_bev: 1.0}
  rgb_only: {lift_rgb: 1.0}
sampler: {kind: ddim, steps: 50}
composition: convex
