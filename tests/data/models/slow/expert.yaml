plugin: faulty
state_dim: 4
action_dim: 2
horizon: 8
n_obs_steps: 2
sleep_ms: 40
