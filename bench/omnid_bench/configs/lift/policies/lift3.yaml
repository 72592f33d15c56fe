# Lift, three experts: proprioception, front+side point cloud, front+wrist RGB.
name: lift3
experts:
  - {name: state, model: lift_state}
  - {name: pc, model: lift_pc}
  - {name: rgb, model: lift_rgb}
weights: {state: 0.34, pc: 0.33, rgb: 0.33}
sampler: {kind: ddim, steps: 10}
composition: convex
