# arm_stack: stack on the arm (omnid-sim --robot arm). The gripper's stack_mask_pad (RGB with
# semantic masks; 19/50 zero-shot on the arm) trained 800 steps on 150 scripted arm stack
# demonstrations (python3 -m omnid_train.pipeline arm_stack_mask_pad): 41/50 nominal, seeds
# 20000-20049, 10 DDIM steps (docs/results.md, "The arm trained on").
name: arm_stack
experts: [{name: stack_mask_pad, model: arm_stack_mask_pad}]
sampler: {kind: ddim, steps: 10}
