# The Gaussian reference experts as EDM denoisers, sampled by the edm ODE sampler.
name: gab_edm
experts: [{name: ga, model: ga_edm}, {name: gb, model: gb_edm}]
weights: {ga: 0.5, gb: 0.5}
sampler: {kind: edm, steps: 18, method: heun}
