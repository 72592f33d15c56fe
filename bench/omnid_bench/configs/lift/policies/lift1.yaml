# Lift, one expert: proprioception only.
name: lift1
experts:
  - {name: state, model: lift_state}
weights: {state: 1.0}
sampler: {kind: ddim, steps: 10}
composition: convex
