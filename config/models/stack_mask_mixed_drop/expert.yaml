# omnid native Diffusion Policy expert; docs/training.md defines every key.
format: omnid-dp-native/1
plugin: dp_native
modality: rgb
cameras: [front, wrist]
weights: weights.safetensors
weights_prefix: {unet: noise_pred_net., obs_encoder: obs_encoder.}
cond_dim: 384
proprio_keys: [eef_pos, gripper]
inputs:
- {kind: rgb, name: front_rgb, camera: front, height: 84, width: 84}
- {kind: mask, name: front_mask, camera: front, height: 84, width: 84}
- {kind: rgb, name: wrist_rgb, camera: wrist, height: 84, width: 84}
- {kind: mask, name: wrist_mask, camera: wrist, height: 84, width: 84}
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
rgb:
  image_height: 84
  image_width: 84
  crop_height: 76
  crop_width: 76
  backbone_widths: [16, 32, 64]
  num_kp: 32
  feature_dim: 64
  mask_labels: 2
  mask_dropout: 0.15
  color_jitter: [0.3, 0.3, 0.3, 0.03]
  rgb_dropout: 0.3
  hires_factor: 0
  hires_widths: [8, 16, 32]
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
    min: [-0.10315101593732834, -0.10479416698217392, 0.009954960085451603, 0.04128223657608032]
    max: [0.10526790469884872, 0.10253873467445374, 0.23981468379497528, 0.07999999821186066]
  extra: {}
training: {objective: ddpm, init_from: stack_mask_pad, distill_from: null, freeze_encoder: false, freeze_backbone: false,
  steps: 12000, total_steps: 12000, batch_size: 64, seed: 0, lr: 0.0001, warmup_steps: 300, ema_power: 0.75,
  dataset: 'stack.hdf5,stack_rand.hdf5', episodes: 600, windows: 35320, pad_after: 15, parameters: 1969220}
