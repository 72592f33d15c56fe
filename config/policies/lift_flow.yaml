# lift_flow: the rectified-flow experts warm-started from the lift experts (config/models/lift_pc_flow,
# lift_rgb_flow, python3 -m omnid_train.pipeline; frozen parent encoders, so the names are the parents'),
# composed with lift's weights in their shared velocity; 3 Euler steps from t = 1 to 0
# (docs/results.md, "Few-step experts").
name: lift_flow
experts:
  - {name: lift_rgb, model: lift_rgb_flow}
  - {name: lift_pc, model: lift_pc_flow}
weights: {lift_pc: 0.4, lift_rgb: 0.6}
sampler: {kind: flow, steps: 3, method: euler}
composition: convex
