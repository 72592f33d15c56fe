# A/B test of three weight settings of the lift policy (docs/experiments.md has a documented run
# under camera_shift). Thompson sampling moves new episodes towards the arm that succeeds more;
# every arm keeps at least 5 % of them.
name: lift_weights
policy: lift
description: lift weights - the first guess, the sweep's choice, and a state-heavy mix
assignment: per_episode
mode: thompson
min_exploration: 0.05
control: first_guess
arms:
  first_guess: {weights: {lift_rgb: 0.4, lift_pc: 0.4, lift_state: 0.2}}   # the shipped default before the sweep
  sweep: {weights: {lift_pc: 0.5, lift_rgb: 0.5}}                           # the 10-step sweep's choice (the 50-step default is pc 0.4 / rgb 0.6)
  state_heavy: {weights: {lift_state: 0.6, lift_pc: 0.2, lift_rgb: 0.2}}   # leans on the blind expert
