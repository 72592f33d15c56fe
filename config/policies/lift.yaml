# lift: three experts trained by scripts/train-all.sh on the same 120 scripted demonstrations.
# Default weights are a first guess, not yet chosen by a sweep (omnid-sim sweep; docs/results.md).
name: lift
experts: [lift_rgb, lift_pc, lift_state]
weights: {lift_rgb: 0.4, lift_pc: 0.4, lift_state: 0.2}
profiles:
  vision: {lift_rgb: 0.5, lift_pc: 0.5}
  rgb_only: {lift_rgb: 1.0}
  pc_only: {lift_pc: 1.0}
  state_only: {lift_state: 1.0}
sampler: {kind: ddim, steps: 10}
composition: convex
