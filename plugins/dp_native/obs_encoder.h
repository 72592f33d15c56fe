// ObsEncoder: one observation history -> the encoder part of the condition vector
// (docs/training.md, "Condition vector"): for each step, oldest first, the RGB feature of each
// camera, then the point-cloud feature, then the low-dim feature.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "expert_config.h"
#include "layers.h"
#include "omnid_plugin.h"
#include "weight_loader.h"

namespace omnid::dp_native {

// The GroupNorm ResNet (docs/training.md, "RGB encoder" steps 3-4): a 3x3 stride-2 stem, then one
// basic block per width (the first stride 1, the others stride 2).
class Backbone {
 public:
  Backbone(const std::vector<int>& widths, const WeightLoader& wl, const std::string& name,
           int in_channels = 3);
  int out_channels() const { return out_channels_; }
  // x: [in_channels, h * w] floats (colours in [0, 1], then any mask channels; pixels row-major)
  // -> y: [out_channels, ho * wo].
  void forward(Matrix x, int h, int w, Matrix* y, int* ho, int* wo) const;

 private:
  struct Block {
    Conv2d conv1, conv2, down;
    GroupNorm gn1, gn2, down_gn;
    bool has_down = false;
  };
  Conv2d conv1_;
  GroupNorm gn1_;
  std::vector<Block> blocks_;
  int out_channels_ = 0;
};

// The centre crop of a u8 HWC image as [3, crop_h * crop_w] floats in [0, 1].
Matrix CropToFloat(const uint8_t* image, int height, int width, int crop_h, int crop_w);

// The same crop with `labels` one-hot channels appended: row 3 + k is 1 where mask == k + 1.
Matrix CropToFloat(const uint8_t* image, const uint8_t* mask, int labels, int height, int width,
                   int crop_h, int crop_w);

// Backbone, SpatialSoftmax keypoints and a linear head, on the centre crop of one u8 HWC image.
class RgbEncoder {
 public:
  RgbEncoder(const ExpertConfig& cfg, const WeightLoader& wl, const std::string& name);
  int out_dim() const { return feature_dim_; }
  // image: u8 [image_height, image_width, 3]; mask: u8 [image_height, image_width] labels when
  // the expert reads masks (rgb.mask_labels > 0), else nullptr; hires: u8 [k image_height,
  // k image_width, 3] when it reads a second resolution (rgb.hires_factor k > 0), else nullptr;
  // out: feature_dim floats.
  void forward(const uint8_t* image, const uint8_t* mask, const uint8_t* hires, float* out) const;

 private:
  int height_, width_, crop_h_, crop_w_, num_kp_, feature_dim_, mask_labels_, hires_factor_;
  Backbone backbone_;
  std::unique_ptr<Backbone> hires_;  // dual resolution: the high-resolution path ...
  Linear lateral_;                   // ... and its 1x1 lateral conv to the low path's channels
  Matrix kp_w_;                      // [channels, num_kp]: the transposed 1x1 keypoint conv
  Eigen::RowVectorXf kp_b_;
  Linear fc_;
};

// DP3's PointNet: per-point [Linear, LayerNorm, ReLU] layers, max over points, Linear, LayerNorm.
class PointNetEncoder {
 public:
  PointNetEncoder(const ExpertConfig& cfg, const WeightLoader& wl, const std::string& name);
  int out_dim() const { return feature_dim_; }
  // points: f32 [num_points, 3]; out: feature_dim floats.
  void forward(const float* points, int64_t num_points, float* out) const;

 private:
  std::vector<Linear> linear_;
  std::vector<LayerNorm> norm_;
  Linear proj_;
  LayerNorm proj_norm_;
  int feature_dim_;
};

// Low-dim MLP over the normalized proprio and extra keys.
class LowDimEncoder {
 public:
  LowDimEncoder(const ExpertConfig& cfg, const WeightLoader& wl, const std::string& name);
  int in_dim() const { return in_dim_; }
  int out_dim() const { return out_dim_; }
  // x: [in_dim, n] normalized inputs -> y: [out_dim, n].
  void forward(const Matrix& x, Matrix* y) const;

 private:
  std::vector<Linear> layers_;
  int in_dim_, out_dim_;
};

}  // namespace omnid::dp_native
