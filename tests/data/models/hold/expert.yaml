plugin: hold
action_dim: 4
horizon: 8
std: 0.02
