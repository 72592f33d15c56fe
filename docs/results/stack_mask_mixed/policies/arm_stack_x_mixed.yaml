# arm_stack's expert beside the gripper's shift-robust stack expert, 0.5 / 0.5, on the arm.
name: arm_stack_x_mixed
experts: [{name: arm_stack_mask_pad, model: arm_stack_mask_pad}, {name: stack_mask_mixed_drop, model: stack_mask_mixed_drop}]
weights: {arm_stack_mask_pad: 0.5, stack_mask_mixed_drop: 0.5}
sampler: {kind: ddim, steps: 10}
composition: convex
