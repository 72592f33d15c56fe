# lift_dit_cm_gated: lift_dit_cm weighted per request by the learned lift gate (trained on the
# parents' features: the transformer student reads lift_rgb's frozen encoder, the point-cloud
# student lift_pc's) times the sensor-health gate; 2 consistency steps.
name: lift_dit_cm_gated
experts:
  - {name: lift_rgb, model: lift_rgb_dit_cm}
  - {name: lift_pc, model: lift_pc_cm}
weights: {lift_rgb: 0.5, lift_pc: 0.5}
gates: [lift_gate, lift_health]
sampler: {kind: consistency, steps: 2}
composition: convex
