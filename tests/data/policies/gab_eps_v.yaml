# An epsilon expert composed with a v-prediction expert of the same schedule: the v output is
# converted to epsilon at the same alpha-bar (exact) before composing.
name: gab_eps_v
experts: [ga, {name: gb, model: gb_v}]
weights: {ga: 0.5, gb: 0.5}
sampler: {kind: ddim, steps: 10}
