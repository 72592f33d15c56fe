# lift: three experts trained by python3 -m omnid_train.pipeline on the same 120 scripted demonstrations.
# Default weights from the sweep lift_pc vs lift_rgb (lift_state 0) at 50 DDIM steps in
# docs/results.md: lift_pc 0.4 / lift_rgb 0.6 had the best mean success over the five variants whose
# depth is clean (grid 0.1, 50 episodes a point, seeds 20000-20049). Under distractors and depth
# noise lift_rgb alone is best: lift_gated.
name: lift
experts: [lift_rgb, lift_pc, lift_state]
weights: {lift_rgb: 0.6, lift_pc: 0.4, lift_state: 0.0}
profiles:
  vision: {lift_rgb: 0.5, lift_pc: 0.5}
  rgb_only: {lift_rgb: 1.0}
  pc_only: {lift_pc: 1.0}
  state_only: {lift_state: 1.0}
# 50 DDIM steps: the step count with the best success of the experts alone and composed on nominal
# (5 to 100 steps, seeds 20000-20049, python3 -m omnid_train.cells sampler-steps; docs/results.md).
sampler: {kind: ddim, steps: 50}
composition: convex
