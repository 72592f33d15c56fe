name: gs
experts: [gs]
sampler: {kind: ddpm, steps: 100}
