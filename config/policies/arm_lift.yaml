# arm_lift: lift on the arm (omnid-sim --robot arm). The gripper's transformer EDM teacher
# (lift_rgb_dit_edm) trained 600 steps on 120 scripted arm demonstrations (arm_lift_rgb_dit_edm:
# 33/50 nominal), then 3000 more on 480 new ones (python3 -m omnid_train.pipeline
# arm_lift_rgb_dit_edm_more): 45/50 on nominal, seeds 20000-20049 (docs/results.md, "The arm").
name: arm_lift
experts: [{name: lift_rgb, model: arm_lift_rgb_dit_edm_more}]
sampler: {kind: edm, steps: 10, method: heun}
