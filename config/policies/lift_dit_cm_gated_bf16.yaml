# lift_dit_cm_gated_bf16: lift_dit_cm_gated with both students in bfloat16 (config/models/
# lift_rgb_dit_cm_bf16, lift_pc_cm_bf16: the same weights, `precision: bf16`, issue 34). Its gates
# are the fp32 policy's. Closed loop against the fp32 policy on paired seeds: docs/performance.md,
# "BF16 experts".
name: lift_dit_cm_gated_bf16
experts:
  - {name: lift_rgb, model: lift_rgb_dit_cm_bf16}
  - {name: lift_pc, model: lift_pc_cm_bf16}
weights: {lift_rgb: 0.5, lift_pc: 0.5}
gates: [lift_gate, lift_health]
sampler: {kind: consistency, steps: 2}
composition: convex
