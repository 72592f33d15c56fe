name: smd_at_8000
experts: [{name: stack_mask_pad, model: smd_at_8000}]
sampler: {kind: ddim, steps: 10}
