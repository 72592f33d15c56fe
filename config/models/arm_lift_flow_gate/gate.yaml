# omnid learned gate (plugins/gate_learned); docs/gates.md defines every key.
format: omnid-gate-learned/1
plugin: gate_learned
weights: weights.safetensors
experts:
- {name: lift_pc, feature_dim: 256, modality: pointcloud}
- {name: lift_rgb, feature_dim: 384, modality: rgb}
hidden: [64, 64]
temperature: 1.0
training:
  steps: 300
  seed: 0
  batch_size: 32
  lr: 0.001
  drop_prob: 0.2
  data: [arm_lift_gate_nominal_10.hdf5, arm_lift_gate_background_10.hdf5, arm_lift_gate_lighting_10.hdf5,
    arm_lift_gate_camera_shift_10.hdf5, arm_lift_gate_distractors_10.hdf5, arm_lift_gate_object_color_10.hdf5,
    arm_lift_gate_depth_noise_10.hdf5, arm_lift_gate_dead_depth_10.hdf5, arm_lift_gate_dead_rgb_10.hdf5]
  experts: [arm_lift_pc_flow, arm_lift_rgb_flow]
