# omnid native Diffusion Policy expert; docs/training.md defines every key.
format: omnid-dp-native/1
plugin: dp_native
modality: bev
cameras: [front, side, wrist]
weights: weights.safetensors
weights_prefix: {unet: noise_pred_net., obs_encoder: obs_encoder.}
cond_dim: 384
proprio_keys: [eef_pos, gripper]
inputs:
- {kind: rgb, name: front_rgb, camera: front, height: 84, width: 84}
- {kind: camera, name: front_camera, camera: front, height: 84, width: 84}
- {kind: rgb, name: side_rgb, camera: side, height: 84, width: 84}
- {kind: camera, name: side_camera, camera: side, height: 84, width: 84}
- {kind: rgb, name: wrist_rgb, camera: wrist, height: 84, width: 84}
- {kind: camera, name: wrist_camera, camera: wrist, height: 84, width: 84}
- {kind: proprio, name: proprio, length: 4}
family: ddpm
action_dim: 4
proprio_dim: 4
extra_dims: {}
horizon: 16
n_obs_steps: 2
n_action_steps: 8
dt: 0.1
backbone: unet
unet:
  diffusion_step_embed_dim: 64
  down_dims: [32, 64, 128]
  kernel_size: 5
  n_groups: 8
  cond_predict_scale: true
transformer: {n_emb: 128, n_layer: 6, n_head: 4, mlp_ratio: 4, p_drop_attn: 0.1}
bev:
  image_height: 84
  image_width: 84
  crop_height: 76
  crop_width: 76
  backbone_widths: [16, 32]
  query_dim: 64
  value_dim: 32
  nx: 16
  ny: 16
  bounds_min: [-0.2, -0.2, 0.0]
  bounds_max: [0.2, 0.2, 0.24]
  anchors: 4
  heads: 2
  points: 2
  blocks: 2
  ffn_dim: 128
  self_attention: false
  reduce_channels: [32, 32]
  feature_dim: 128
lowdim:
  proprio_keys: [eef_pos, gripper]
  use_proprio: true
  extra_keys: []
  mlp_sizes: [64, 64]
schedule: {num_train_timesteps: 100, beta_schedule: squaredcos_cap_v2, beta_start: 0.0001, beta_end: 0.02,
  prediction_type: epsilon, clip_sample: true, clip_sample_range: 1.0, variance_type: fixed_small}
normalization:
  action:
    min: [-0.10315734148025513, -0.10485007613897324, 0.011710275895893574, -1.0]
    max: [0.10594548285007477, 0.1025419682264328, 0.23845307528972626, 1.0]
  proprio:
    min: [-0.10315101593732834, -0.10499057173728943, 0.009954960085451603, 0.041239216923713684]
    max: [0.10526790469884872, 0.10253873467445374, 0.23995010554790497, 0.07999999821186066]
  extra: {}
training: {objective: ddpm, init_from: stack_bev, distill_from: null, freeze_encoder: false, steps: 300,
  total_steps: 300, batch_size: 32, seed: 0, lr: 0.0001, warmup_steps: 30, ema_power: 0.75, dataset: stack.hdf5,
  episodes: 300, windows: 17660, pad_after: 15, parameters: 1988596, refit_normalization: true, action_normalization_from: stack_mask_pad}
