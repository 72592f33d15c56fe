name: gab_split
policy: gab
salt: gab-split-v1
assignment: sticky
mode: fixed
arms:
  control: {profile: a_only, split: 30}
  blend: {weights: {ga: 0.25, gb: 0.75}, split: 70}
