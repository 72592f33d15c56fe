name: gab_episode
policy: gab
assignment: per_episode
arms:
  a: {weights: {ga: 1.0}}
  b: {weights: {gb: 1.0}}
