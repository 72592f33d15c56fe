plugin: faulty
state_dim: 4
action_dim: 2
horizon: 8
n_obs_steps: 2
fail_encode_on: 7
fail_predict_on: 13
