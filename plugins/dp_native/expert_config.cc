#include "expert_config.h"

#include <filesystem>
#include <stdexcept>

#include "omnid_expert_yaml.hpp"

namespace omnid::dp_native {

using Reader = omnid::sdk::YamlReader;

int ExpertConfig::lowdim_dim() const {
  int n = lowdim.use_proprio ? proprio_dim : 0;
  for (int d : lowdim.extra_dims) n += d;
  return n;
}

namespace {

// format, modality, cameras, weights and the chunk's shape.
void ReadShape(const Reader& r, const YAML::Node& y, ExpertConfig& c) {
  // Every key omnid_train writes (training/omnid_train/export.py); proprio_keys, inputs and
  // training document the expert and are not read here.
  r.allow(y, "", {"format",       "plugin",         "modality",   "cameras",
                  "weights",      "weights_prefix", "precision",  "cond_dim",
                  "proprio_keys", "inputs",         "family",     "family_params",
                  "action_dim",   "proprio_dim",    "extra_dims", "horizon",
                  "n_obs_steps",  "n_action_steps", "dt",         "backbone",
                  "unet",         "transformer",    "rgb",        "bev",
                  "pointcloud",   "lowdim",         "schedule",   "normalization",
                  "training"});
  r.allow(y["weights_prefix"], "weights_prefix", {"unet", "obs_encoder"});
  std::string format;
  r.opt(y, "format", "", &format);
  if (!format.empty() && format != "omnid-dp-native/1")
    r.fail("format", "'" + format + "' is not omnid-dp-native/1");
  c.modality = r.req<std::string>(y, "modality");
  if (c.modality != "state" && c.modality != "rgb" && c.modality != "depth" &&
      c.modality != "bev" && c.modality != "pointcloud")
    r.fail("modality", "'" + c.modality + "' is not state, rgb, depth, pointcloud or bev");
  r.opt(y, "cameras", "", &c.cameras);
  r.opt(y, "weights", "", &c.weights);
  r.opt(y, "precision", "", &c.precision);
  if (c.precision != "fp32" && c.precision != "bf16")
    r.fail("precision", "'" + c.precision + "' is not fp32 or bf16");
  r.opt(y["weights_prefix"], "unet", "weights_prefix", &c.unet_prefix);
  r.opt(y["weights_prefix"], "obs_encoder", "weights_prefix", &c.encoder_prefix);
  r.opt(y, "cond_dim", "", &c.cond_dim);
  r.opt(y, "action_dim", "", &c.action_dim);
  r.opt(y, "proprio_dim", "", &c.proprio_dim);
  r.opt(y, "horizon", "", &c.horizon);
  r.opt(y, "n_obs_steps", "", &c.n_obs_steps);
  r.opt(y, "n_action_steps", "", &c.n_action_steps);
  r.opt(y, "dt", "", &c.dt);
  r.positive("action_dim", c.action_dim);
  r.positive("horizon", c.horizon);
  r.positive("n_obs_steps", c.n_obs_steps);
  r.positive("n_action_steps", c.n_action_steps);
}

// The denoiser: a U-Net or a transformer, and their sizes.
void ReadBackbone(const Reader& r, const YAML::Node& y, ExpertConfig& c) {
  r.allow(
      y["unet"], "unet",
      {"diffusion_step_embed_dim", "down_dims", "kernel_size", "n_groups", "cond_predict_scale"});
  r.allow(y["transformer"], "transformer",
          {"n_emb", "n_layer", "n_head", "mlp_ratio", "p_drop_attn"});
  r.opt(y, "backbone", "", &c.backbone);
  if (c.backbone != "unet" && c.backbone != "transformer")
    r.fail("backbone", "expected unet or transformer, got '" + c.backbone + "'");
  const YAML::Node tr = y["transformer"];
  r.opt(tr, "n_emb", "transformer", &c.transformer.n_emb);
  r.opt(tr, "n_layer", "transformer", &c.transformer.n_layer);
  r.opt(tr, "n_head", "transformer", &c.transformer.n_head);
  r.opt(tr, "mlp_ratio", "transformer", &c.transformer.mlp_ratio);
  r.positive("transformer.n_layer", c.transformer.n_layer);
  r.positive("transformer.mlp_ratio", c.transformer.mlp_ratio);
  if (c.transformer.n_head <= 0 || c.transformer.n_emb <= 0 || c.transformer.n_emb % 2 ||
      c.transformer.n_emb % c.transformer.n_head)
    r.fail("transformer", "n_emb must be even and divisible by n_head");
  const YAML::Node u = y["unet"];
  r.opt(u, "diffusion_step_embed_dim", "unet", &c.unet.step_embed_dim);
  r.opt(u, "down_dims", "unet", &c.unet.down_dims);
  r.opt(u, "kernel_size", "unet", &c.unet.kernel_size);
  r.opt(u, "n_groups", "unet", &c.unet.n_groups);
  r.opt(u, "cond_predict_scale", "unet", &c.unet.cond_predict_scale);
  r.positive("unet.down_dims", c.unet.down_dims);
  if (c.unet.step_embed_dim < 4 || c.unet.step_embed_dim % 2)
    r.fail("unet.diffusion_step_embed_dim", "must be even and at least 4");
  if (c.unet.kernel_size <= 0 || c.unet.kernel_size % 2 == 0)
    r.fail("unet.kernel_size", "must be odd");
  const int levels = int(c.unet.down_dims.size());
  if (c.horizon % (1 << (levels - 1)) != 0)
    r.fail("horizon", std::to_string(c.horizon) + " is not divisible by 2^" +
                          std::to_string(levels - 1) + " (the U-Net's down levels)");
}

// OmniD's BEV encoder.
void ReadBev(const Reader& r, const YAML::Node& y, ExpertConfig& c) {
  if (!c.has_bev()) return;
  const YAML::Node n = y["bev"];
  r.allow(n, "bev",
          {"image_height", "image_width", "crop_height", "crop_width", "backbone_widths",
           "query_dim", "value_dim", "nx", "ny", "bounds_min", "bounds_max", "anchors", "heads",
           "points", "blocks", "ffn_dim", "self_attention", "reduce_channels", "feature_dim"});
  auto& b = c.bev;
  r.opt(n, "image_height", "bev", &b.image_height);
  r.opt(n, "image_width", "bev", &b.image_width);
  r.opt(n, "crop_height", "bev", &b.crop_height);
  r.opt(n, "crop_width", "bev", &b.crop_width);
  r.opt(n, "backbone_widths", "bev", &b.backbone_widths);
  r.opt(n, "query_dim", "bev", &b.query_dim);
  r.opt(n, "value_dim", "bev", &b.value_dim);
  r.opt(n, "nx", "bev", &b.nx);
  r.opt(n, "ny", "bev", &b.ny);
  std::vector<float> lo(b.bounds_min.begin(), b.bounds_min.end()),
      hi(b.bounds_max.begin(), b.bounds_max.end());
  r.opt(n, "bounds_min", "bev", &lo);
  r.opt(n, "bounds_max", "bev", &hi);
  if (lo.size() != 3 || hi.size() != 3) r.fail("bev.bounds_min/bounds_max", "need 3 values each");
  for (size_t k = 0; k < 3; ++k) {
    b.bounds_min[k] = lo[k];
    b.bounds_max[k] = hi[k];
  }
  r.opt(n, "anchors", "bev", &b.anchors);
  r.opt(n, "heads", "bev", &b.heads);
  r.opt(n, "points", "bev", &b.points);
  r.opt(n, "blocks", "bev", &b.blocks);
  r.opt(n, "ffn_dim", "bev", &b.ffn_dim);
  r.opt(n, "self_attention", "bev", &b.self_attention);
  r.opt(n, "reduce_channels", "bev", &b.reduce_channels);
  r.opt(n, "feature_dim", "bev", &b.feature_dim);
  if (c.cameras.empty()) r.fail("cameras", "a bev expert needs at least one camera");
  r.positive("bev.backbone_widths", b.backbone_widths);
  r.positive("bev.reduce_channels", b.reduce_channels);
  for (const auto& [key, v] :
       std::vector<std::pair<std::string, int>>{{"query_dim", b.query_dim},
                                                {"value_dim", b.value_dim},
                                                {"nx", b.nx},
                                                {"ny", b.ny},
                                                {"anchors", b.anchors},
                                                {"heads", b.heads},
                                                {"points", b.points},
                                                {"blocks", b.blocks},
                                                {"ffn_dim", b.ffn_dim},
                                                {"feature_dim", b.feature_dim}})
    r.positive("bev." + key, v);
  if (b.value_dim % b.heads || b.query_dim % b.heads)
    r.fail("bev.heads", "must divide query_dim and value_dim");
  if (b.crop_height <= 0 || b.crop_height > b.image_height || b.crop_width <= 0 ||
      b.crop_width > b.image_width)
    r.fail("bev", "crop must be positive and fit the image size");
}

// The RGB encoder (masks, dual resolution).
void ReadRgb(const Reader& r, const YAML::Node& y, ExpertConfig& c) {
  if (!c.has_rgb()) return;
  const YAML::Node n = y["rgb"];
  r.allow(n, "rgb",
          {"image_height", "image_width", "crop_height", "crop_width", "backbone_widths", "num_kp",
           "feature_dim", "mask_labels", "mask_dropout", "color_jitter", "rgb_dropout",
           "hires_factor", "hires_widths"});
  r.opt(n, "image_height", "rgb", &c.rgb.image_height);
  r.opt(n, "image_width", "rgb", &c.rgb.image_width);
  r.opt(n, "crop_height", "rgb", &c.rgb.crop_height);
  r.opt(n, "crop_width", "rgb", &c.rgb.crop_width);
  r.opt(n, "backbone_widths", "rgb", &c.rgb.backbone_widths);
  r.opt(n, "num_kp", "rgb", &c.rgb.num_kp);
  r.opt(n, "feature_dim", "rgb", &c.rgb.feature_dim);
  r.opt(n, "mask_labels", "rgb", &c.rgb.mask_labels);
  r.opt(n, "hires_factor", "rgb", &c.rgb.hires_factor);
  r.opt(n, "hires_widths", "rgb", &c.rgb.hires_widths);
  if (c.rgb.hires_factor < 0 || c.rgb.hires_factor > 8)
    r.fail("rgb.hires_factor", "expected 0..8, got " + std::to_string(c.rgb.hires_factor));
  if (c.rgb.hires_factor > 0) r.positive("rgb.hires_widths", c.rgb.hires_widths);
  if (c.rgb.mask_labels < 0 || c.rgb.mask_labels > 255)
    r.fail("rgb.mask_labels", "expected 0..255, got " + std::to_string(c.rgb.mask_labels));
  if (c.cameras.empty()) r.fail("cameras", "an rgb expert needs at least one camera");
  r.positive("rgb.backbone_widths", c.rgb.backbone_widths);
  r.positive("rgb.num_kp", c.rgb.num_kp);
  r.positive("rgb.feature_dim", c.rgb.feature_dim);
  if (c.rgb.crop_height <= 0 || c.rgb.crop_height > c.rgb.image_height || c.rgb.crop_width <= 0 ||
      c.rgb.crop_width > c.rgb.image_width)
    r.fail("rgb", "crop must be positive and fit the image size");
}

// The point-cloud encoder.
void ReadPointCloud(const Reader& r, const YAML::Node& y, ExpertConfig& c) {
  if (!c.has_points()) return;
  const YAML::Node n = y["pointcloud"];
  r.allow(n, "pointcloud",
          {"num_points", "bounds_min", "bounds_max", "pointnet_channels", "feature_dim"});
  r.opt(n, "num_points", "pointcloud", &c.pointcloud.num_points);
  std::vector<float> lo(c.pointcloud.bounds_min.begin(), c.pointcloud.bounds_min.end());
  std::vector<float> hi(c.pointcloud.bounds_max.begin(), c.pointcloud.bounds_max.end());
  r.opt(n, "bounds_min", "pointcloud", &lo);
  r.opt(n, "bounds_max", "pointcloud", &hi);
  if (lo.size() != 3 || hi.size() != 3) r.fail("pointcloud.bounds_min", "needs 3 values");
  for (int k = 0; k < 3; ++k)
    c.pointcloud.bounds_min[k] = lo[k], c.pointcloud.bounds_max[k] = hi[k];
  r.opt(n, "pointnet_channels", "pointcloud", &c.pointcloud.channels);
  r.opt(n, "feature_dim", "pointcloud", &c.pointcloud.feature_dim);
  if (c.cameras.empty()) r.fail("cameras", "a point-cloud expert needs at least one camera");
  r.positive("pointcloud.num_points", c.pointcloud.num_points);
  r.positive("pointcloud.pointnet_channels", c.pointcloud.channels);
  r.positive("pointcloud.feature_dim", c.pointcloud.feature_dim);
}

// Proprioception and extra low-dimensional inputs.
void ReadLowdim(const Reader& r, const YAML::Node& y, ExpertConfig& c) {
  r.allow(y["lowdim"], "lowdim", {"proprio_keys", "use_proprio", "extra_keys", "mlp_sizes"});
  const YAML::Node low = y["lowdim"];
  r.opt(low, "use_proprio", "lowdim", &c.lowdim.use_proprio);
  r.opt(low, "extra_keys", "lowdim", &c.lowdim.extra_keys);
  r.opt(low, "mlp_sizes", "lowdim", &c.lowdim.mlp_sizes);
  for (const auto& k : c.lowdim.extra_keys) {
    int d = 0;
    r.opt(y["extra_dims"], k, "extra_dims", &d);
    if (d <= 0) r.fail("extra_dims." + k, "needs the positive length of extra key '" + k + "'");
    c.lowdim.extra_dims.push_back(d);
  }
  if (c.lowdim_dim() > 0) r.positive("lowdim.mlp_sizes", c.lowdim.mlp_sizes);
  if (c.lowdim.use_proprio) r.positive("proprio_dim", c.proprio_dim);
  if (!c.has_rgb() && !c.has_bev() && !c.has_points() && c.lowdim_dim() == 0)
    r.fail("lowdim", "the expert has no observation input");
}

// The noise schedule and the model family.
void ReadFamily(const Reader& r, const YAML::Node& y, ExpertConfig& c) {
  c.schedule = omnid::sdk::read_schedule(r, y["schedule"]);
  omnid_noise_levels noise{};
  omnid::sdk::read_family(r, y, &c.family.family, &noise);
  c.family.sigma_min = noise.sigma_min;
  c.family.sigma_max = noise.sigma_max;
  c.family.sigma_data = noise.sigma_data;
  c.family.rho = noise.rho;
  if (const YAML::Node f = y["family_params"]) {
    r.opt(f, "noise_scale", "family_params", &c.family.noise_scale);
    r.opt(f, "noise_offset", "family_params", &c.family.noise_offset);
    r.opt(f, "time_scale", "family_params", &c.family.time_scale);
  }
}

// Action and low-dimensional statistics.
void ReadNormalization(const Reader& r, const YAML::Node& y, ExpertConfig& c) {
  r.allow(y["normalization"], "normalization", {"action", "proprio", "extra"});
  const YAML::Node norm = y["normalization"];
  if (!norm || !norm.IsMap()) r.fail("normalization", "missing (action and low-dim statistics)");
  c.action_norm = r.minmax(norm["action"], "normalization.action", size_t(c.action_dim));
  if (c.lowdim.use_proprio)
    c.proprio_norm = r.minmax(norm["proprio"], "normalization.proprio", size_t(c.proprio_dim));
  for (size_t i = 0; i < c.lowdim.extra_keys.size(); ++i) {
    const std::string& k = c.lowdim.extra_keys[i];
    c.extra_norm.push_back(r.minmax(norm["extra"] ? norm["extra"][k] : YAML::Node(),
                                    "normalization.extra." + k, size_t(c.lowdim.extra_dims[i])));
  }
}

}  // namespace

ExpertConfig ExpertConfig::Load(const std::string& path, const std::string& model_dir) {
  ExpertConfig c;
  c.file = path;
  c.dir = model_dir.empty() ? std::filesystem::path(path).parent_path().string() : model_dir;
  const Reader r(path);
  const YAML::Node y = r.load();

  ReadShape(r, y, c);
  ReadBackbone(r, y, c);
  ReadBev(r, y, c);
  ReadRgb(r, y, c);
  ReadPointCloud(r, y, c);
  ReadLowdim(r, y, c);
  ReadFamily(r, y, c);
  ReadNormalization(r, y, c);
  return c;
}

}  // namespace omnid::dp_native
