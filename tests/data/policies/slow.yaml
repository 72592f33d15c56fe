name: slow
experts: [slow]
sampler: {kind: ddim, steps: 10}
