# arm_lift_flow: lift on the arm (omnid-sim --robot arm) with the arm's rectified-flow experts: the
# gripper's lift_pc_flow and lift_rgb_flow trained on 480 scripted arm demonstrations
# (python3 -m omnid_train.pipeline arm_lift_pc_flow arm_lift_rgb_flow), composed as lift_flow
# composes the gripper's (0.4 / 0.6), 3 Euler steps. docs/results.md, "The arm".
name: arm_lift_flow
experts:
  - {name: lift_rgb, model: arm_lift_rgb_flow}
  - {name: lift_pc, model: arm_lift_pc_flow}
weights: {lift_pc: 0.4, lift_rgb: 0.6}
profiles:
  pc_only: {lift_pc: 1.0}
  rgb_only: {lift_rgb: 1.0}
sampler: {kind: flow, steps: 3, method: euler}
composition: convex
