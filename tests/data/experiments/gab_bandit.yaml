name: gab_bandit
policy: gab
mode: thompson
min_exploration: 0.05
arms:
  worse: {weights: {ga: 1.0}}
  better: {weights: {gb: 1.0}}
