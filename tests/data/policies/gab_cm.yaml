# The Gaussian reference experts as consistency functions, one step by default.
name: gab_cm
experts: [{name: ga, model: ga_consistency}, {name: gb, model: gb_consistency}]
weights: {ga: 0.5, gb: 0.5}
sampler: {kind: consistency, steps: 1}
