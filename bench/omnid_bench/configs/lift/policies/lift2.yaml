# Lift, two experts: proprioception and the front+side point cloud.
name: lift2
experts:
  - {name: state, model: lift_state}
  - {name: pc, model: lift_pc}
weights: {state: 0.5, pc: 0.5}
sampler: {kind: ddim, steps: 10}
composition: convex
