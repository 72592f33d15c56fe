# arm_lift_flow_gated: arm_lift_flow's two rectified-flow experts weighted per request by a learned
# gate trained on the arm's own demos under every variant (config/models/arm_lift_flow_gate:
# python3 -m omnid_train.pipeline arm_lift_flow_gate, lift_gate's recipe, 300 steps), then the
# sensor-health gate; 3 Euler steps. docs/results.md, "The arm trained on".
name: arm_lift_flow_gated
experts:
  - {name: lift_rgb, model: arm_lift_rgb_flow}
  - {name: lift_pc, model: arm_lift_pc_flow}
weights: {lift_pc: 0.5, lift_rgb: 0.5}
gates: [arm_lift_flow_gate, lift_health]
sampler: {kind: flow, steps: 3, method: euler}
composition: convex
