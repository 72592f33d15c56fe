name: smd_at_7000
experts: [{name: stack_mask_pad, model: smd_at_7000}]
sampler: {kind: ddim, steps: 10}
