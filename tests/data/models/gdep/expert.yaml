# Needs the `front` camera: dropped (and the others renormalized) when it is missing.
plugin: gaussian
modality: depth
state_dim: 0
cameras: [front]
depth: true
image_size: [84, 84]
action_dim: 2
horizon: 8
n_obs_steps: 2
n_action_steps: 4
dt: 0.1
mean: 0.3
std: 0.05
schedule: {num_train_timesteps: 100, beta_schedule: squaredcos_cap_v2, prediction_type: epsilon, clip_sample: true}
