# arm_lift_cm: the arm's transformer consistency student (config/models/arm_lift_rgb_dit_cm,
# distilled 700 steps from arm_lift_rgb_dit_edm_more on its 480 demos with its encoder frozen:
# python3 -m omnid_train.pipeline arm_lift_rgb_dit_cm), 2 consistency steps: the arm's few-step
# policy. docs/results.md, "The arm trained on".
name: arm_lift_cm
experts: [{name: lift_rgb, model: arm_lift_rgb_dit_cm}]
sampler: {kind: consistency, steps: 2}
