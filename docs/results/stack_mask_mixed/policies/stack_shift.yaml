# stack_shift: stack_mask_pad (the best on nominal stack) beside stack_mask_mixed_drop (trained on
# nominal and appearance-randomized demos with colour dropout, issue 35), at fixed weights.
# Not shipped (docs/results.md, "stack_mask_mixed_drop to 12000 steps"): serve it with
# omnid_train.cells --policy-file.
name: stack_shift
experts: [stack_mask_pad, stack_mask_mixed_drop]
weights: {stack_mask_pad: 0.5, stack_mask_mixed_drop: 0.5}
sampler: {kind: ddim, steps: 10}
composition: convex
