# Two Gaussian experts composed: the demo and test policy.
name: gab
experts:
  - {name: ga, model: gauss_a}
  - {name: gb, model: gauss_b}
weights: {ga: 0.5, gb: 0.5}
profiles:
  a_only: {ga: 1.0, gb: 0.0}
  b_heavy: {ga: 0.2, gb: 0.8}
sampler: {kind: ddim, steps: 10}
composition: convex
