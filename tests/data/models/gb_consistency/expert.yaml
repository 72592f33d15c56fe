plugin: gaussian
modality: state
state_dim: 4
action_dim: 2
horizon: 8
n_obs_steps: 2
n_action_steps: 4
dt: 0.1
mean: [0.4, -0.4]
std: 0.05
schedule: {clip_sample: true}
family: consistency
family_params: {sigma_min: 0.002, sigma_max: 80.0}
