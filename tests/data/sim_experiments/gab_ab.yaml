# An experiment over config/'s Gaussian demo policy, for omnid-sim ab's test.
name: gab_ab
policy: gab
mode: thompson
arms:
  a: {weights: {ga: 1.0}}
  b: {weights: {gb: 1.0}}
