name: bad_sampler
experts: [ga]
sampler: {kind: euler, steps: 10}
