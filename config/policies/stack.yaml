# stack: three experts trained by python3 -m omnid_train.pipeline on the same 200 scripted demonstrations.
# Default weights from the sweep stack_pc vs stack_rgb (stack_state 0) in docs/results.md: 50
# nominal episodes a point, seeds 9100-9149. The only success was stack_pc alone (1/50); among the
# mixtures, w_pc 0.8 picked the red cube most often (4/50; 1-3 elsewhere), so the default is the
# best composition, not a single expert.
name: stack
experts: [stack_rgb, stack_pc, stack_state]
weights: {stack_rgb: 0.2, stack_pc: 0.8, stack_state: 0.0}
profiles:
  rgb_only: {stack_rgb: 1.0}
  pc_only: {stack_pc: 1.0}
  state_only: {stack_state: 1.0}
sampler: {kind: ddim, steps: 10}
composition: convex
