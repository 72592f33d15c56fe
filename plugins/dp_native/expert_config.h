// ExpertConfig: what dp_native reads from expert.yaml (docs/training.md, "The expert folder").
// Every key it accepts is declared (an unknown key fails the load naming the nearest known one);
// missing optional keys take omnid_train's defaults.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "omnid_expert_yaml.hpp"
#include "omnid_plugin.h"

namespace omnid::dp_native {

using omnid::sdk::MinMax;

struct ExpertConfig {
  std::string file, dir;
  std::string modality;  // state | rgb | depth | pointcloud | bev
  std::vector<std::string> cameras;
  std::string weights = "weights.safetensors";
  // fp32, or bf16: every layer's weights rounded to bfloat16 and its products run on bfloat16
  // inputs with float32 sums (bf16_gemm.h).
  std::string precision = "fp32";
  std::string unet_prefix = "noise_pred_net.", encoder_prefix = "obs_encoder.";
  int cond_dim = -1;  // the encoder's output size as written by the trainer; -1: not given
  int action_dim = 4, proprio_dim = 4, horizon = 16, n_obs_steps = 2, n_action_steps = 8;
  float dt = 0.1f;

  struct Unet {
    int step_embed_dim = 64;
    std::vector<int> down_dims{32, 64, 128};
    int kernel_size = 5, n_groups = 8;
    bool cond_predict_scale = true;
  } unet;
  std::string backbone = "unet";  // unet | transformer
  struct Transformer {            // omnid_train's TransformerConfig (dit.py)
    int n_emb = 128, n_layer = 6, n_head = 4, mlp_ratio = 4;
  } transformer;
  struct Rgb {
    int image_height = 84, image_width = 84, crop_height = 76, crop_width = 76;
    std::vector<int> backbone_widths{16, 32, 64};
    int num_kp = 32, feature_dim = 64;
    int mask_labels = 0;   // semantic-mask labels read as extra input channels (0: no masks)
    int hires_factor = 0;  // dual resolution: also <camera>_rgb_hi at k times the size (0: off)
    std::vector<int> hires_widths{8, 16, 32};
  } rgb;
  struct Bev {  // OmniD's BEV encoder (docs/training.md, "BEV expert")
    int image_height = 84, image_width = 84, crop_height = 76, crop_width = 76;
    std::vector<int> backbone_widths{16, 32};
    int query_dim = 64, value_dim = 32, nx = 16, ny = 16;
    std::array<float, 3> bounds_min{-0.2f, -0.2f, 0.0f}, bounds_max{0.2f, 0.2f, 0.24f};
    int anchors = 4, heads = 2, points = 2, blocks = 2, ffn_dim = 128;
    bool self_attention = false;
    std::vector<int> reduce_channels{32, 32};
    int feature_dim = 128;
  } bev;
  struct PointCloud {
    int num_points = 512;
    std::array<float, 3> bounds_min{-0.5f, -0.5f, 0.005f}, bounds_max{0.5f, 0.5f, 0.6f};
    std::vector<int> channels{32, 64, 128};
    int feature_dim = 64;
  } pointcloud;
  struct LowDim {
    bool use_proprio = true;
    std::vector<std::string> extra_keys;
    std::vector<int> extra_dims;  // one per extra key, from extra_dims
    std::vector<int> mlp_sizes{64, 64};
  } lowdim;
  omnid_schedule schedule{};
  // The model family (docs/training.md, "Few-step experts"): ddpm, edm, consistency or flow, and
  // its noise parametrization.
  struct Family {
    omnid_family family = OMNID_FAMILY_DDPM;
    float sigma_min = 0.02f, sigma_max = 80.0f, sigma_data = 0.5f, rho = 7.0f;
    float noise_scale = 22.0f, noise_offset = 50.0f;  // c_noise = scale ln(sigma) + offset
    float time_scale = 100.0f;                        // flow: c_noise = time_scale t
  } family;

  MinMax action_norm, proprio_norm;
  std::vector<MinMax> extra_norm;  // one per extra key

  bool has_rgb() const { return modality == "rgb"; }
  bool has_bev() const { return modality == "bev"; }
  bool has_points() const { return modality == "depth" || modality == "pointcloud"; }
  int lowdim_dim() const;

  // Parses and checks `path`; throws std::runtime_error naming the file and the key.
  static ExpertConfig Load(const std::string& path, const std::string& model_dir);
};

}  // namespace omnid::dp_native
