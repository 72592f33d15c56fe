# The Gaussian reference experts as rectified-flow velocity fields.
name: gab_flow
experts: [{name: ga, model: ga_flow}, {name: gb, model: gb_flow}]
weights: {ga: 0.5, gb: 0.5}
sampler: {kind: flow, steps: 10, method: euler}
