name: gab
experts: [ga, gb]
weights: {ga: 0.5, gb: 0.5}
profiles:
  a_only: {ga: 1.0, gb: 0.0}
  mostly_b: {ga: 0.25, gb: 0.75}
sampler: {kind: ddim, steps: 10}
composition: convex
