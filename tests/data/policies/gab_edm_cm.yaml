# An EDM denoiser composed with a consistency function: both give an x0 estimate at one sigma.
name: gab_edm_cm
experts: [{name: ga, model: ga_edm}, {name: gb, model: gb_consistency}]
weights: {ga: 0.5, gb: 0.5}
sampler: {kind: consistency, steps: 2}
