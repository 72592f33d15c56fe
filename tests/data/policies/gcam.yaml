name: gcam
experts: [ga, gcam]
weights: {ga: 0.5, gcam: 0.5}
sampler: {kind: ddim, steps: 10}
