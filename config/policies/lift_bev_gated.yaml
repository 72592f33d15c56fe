# lift_bev_gated: the BEV, RGB and point-cloud experts weighted per request by a learned gate over
# all three (config/models/lift_bev_gate, plugin gate_learned, trained like lift_gate on demos
# under every omnid-sim variant, 200 steps: python3 -m omnid_train.pipeline lift_bev_gate),
# then the sensor-health gate (config/models/lift_health; a BEV expert reads every camera's RGB).
name: lift_bev_gated
experts: [lift_bev, lift_rgb, lift_pc]
weights: {lift_bev: 0.34, lift_rgb: 0.33, lift_pc: 0.33}
gates: [lift_bev_gate, lift_health]
sampler: {kind: ddim, steps: 50}
composition: convex
