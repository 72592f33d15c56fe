# arm_lift: lift on the arm (omnid-sim --robot arm). The gripper's transformer EDM teacher
# (lift_rgb_dit_edm) trained 600 more steps on 120 scripted arm demonstrations
# (python3 -m omnid_train.pipeline arm_lift_rgb_dit_edm). 33/50 on nominal and on camera_shift,
# where the gripper's own expert gets 8 and 6 zero-shot and their 0.5 / 0.5 composition 17 and 15
# (docs/results.md, "The arm").
name: arm_lift
experts: [{name: lift_rgb, model: arm_lift_rgb_dit_edm}]
sampler: {kind: edm, steps: 10, method: heun}
