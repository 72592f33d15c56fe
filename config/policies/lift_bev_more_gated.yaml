# lift_bev_more_gated: the BEV expert trained on 4x the lift demonstrations (config/models/
# lift_bev_more), the RGB and the point-cloud experts, weighted per request by a learned gate over
# all three (config/models/lift_bev_more_gate: python3 -m omnid_train.pipeline lift_bev_more_gate,
# trained as lift_bev_gate is, issue 36), then the sensor-health gate (config/models/lift_health).
name: lift_bev_more_gated
experts: [{name: lift_bev, model: lift_bev_more}, lift_rgb, lift_pc]
weights: {lift_bev: 0.34, lift_rgb: 0.33, lift_pc: 0.33}
gates: [lift_bev_more_gate, lift_health]
sampler: {kind: ddim, steps: 50}
composition: convex
