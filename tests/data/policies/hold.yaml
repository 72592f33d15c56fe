name: hold
experts: [hold]
sampler: {kind: ddpm, steps: 100}
