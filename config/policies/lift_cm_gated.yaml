# lift_cm_gated: the consistency students weighted per request by the learned lift gate (trained on
# the parents' features, which the students share: they were trained with frozen encoders) times
# the sensor-health gate; 2 consistency steps.
name: lift_cm_gated
experts:
  - {name: lift_rgb, model: lift_rgb_cm}
  - {name: lift_pc, model: lift_pc_cm}
weights: {lift_rgb: 0.5, lift_pc: 0.5}
gates: [lift_gate, lift_health]
sampler: {kind: consistency, steps: 2}
composition: convex
