name: gv
experts: [gv]
sampler: {kind: ddim, steps: 10}
