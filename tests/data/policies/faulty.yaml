name: faulty
experts: [ga, faulty]
weights: {ga: 0.5, faulty: 0.5}
sampler: {kind: ddim, steps: 5}
