name: health_small
experts: [ga, gcam, gdep]
weights: {ga: 0.2, gcam: 0.4, gdep: 0.4}
gate: health_gate_small
sampler: {kind: ddim, steps: 5}
