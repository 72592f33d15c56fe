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
- {kind: rgb, name: wrist_rgb, camera: wrist, height: 84, width: 84}
- {kind: proprio, name: proprio, length: 4}
family: consistency
family_params: {sigma_min: 0.02, sigma_max: 80.0, sigma_data: 0.5, rho: 7.0, noise_scale: 22.0, noise_offset: 50.0,
  p_mean: -1.2, p_std: 1.2, time_scale: 100.0}
action_dim: 4
proprio_dim: 4
extra_dims: {}
horizon: 16
n_obs_steps: 2
n_action_steps: 8
dt: 0.1
backbone: transformer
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
  mask_labels: 0
  mask_dropout: 0.0
  color_jitter: [0.0, 0.0, 0.0, 0.0]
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
    min: [-0.10288766026496887, -0.10485007613897324, 0.011710275895893574, -1.0]
    max: [0.1018463522195816, 0.10156618803739548, 0.24009649455547333, 1.0]
  proprio:
    min: [-0.10288479924201965, -0.10479416698217392, 0.010564547032117844, 0.0409894622862339]
    max: [0.1018364280462265, 0.10155942291021347, 0.2394876778125763, 0.07999999821186066]
  extra: {}
training: {objective: consistency, init_from: null, distill_from: arm_lift_rgb_dit_edm_more, freeze_encoder: true,
  freeze_backbone: false, steps: 700, total_steps: 700, batch_size: 64, seed: 0, lr: 0.0001, warmup_steps: 70,
  ema_power: 0.75, dataset: arm_lift_more.hdf5, episodes: 480, windows: 10527, pad_after: 7, parameters: 2071268}
