# stack: three experts trained by scripts/train-all.sh on the same 200 scripted demonstrations.
# Default weights from the sweep stack_pc vs stack_rgb (stack_state 0) in docs/results.md: the
# composition with the most successes (then picks) of 20 nominal episodes a point, seeds 9100-9119.
# Every point had 0 successes; picks were 0, 0, 1, 2, 2 for w_pc = 0, 0.25, 0.5, 0.75, 1.
name: stack
experts: [stack_rgb, stack_pc, stack_state]
weights: {stack_rgb: 0.25, stack_pc: 0.75, stack_state: 0.0}
profiles:
  rgb_only: {stack_rgb: 1.0}
  pc_only: {stack_pc: 1.0}
  state_only: {stack_state: 1.0}
sampler: {kind: ddim, steps: 10}
composition: convex
