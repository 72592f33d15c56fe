# A Gaussian reference expert: actions ~ N(mean, std^2), exact noise prediction.
plugin: gaussian
modality: state
state_dim: 4
action_dim: 4
horizon: 16
n_obs_steps: 2
n_action_steps: 8
dt: 0.1
mean: [-0.5, -0.25, 0.0, 0.25]
std: 0.05
schedule:
  num_train_timesteps: 100
  beta_schedule: squaredcos_cap_v2
  prediction_type: epsilon
  clip_sample: true
  clip_sample_range: 1.0
