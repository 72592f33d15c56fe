// ObsEncoder: one observation history -> the encoder part of the condition vector
// (docs/training.md, "Condition vector"): for each step, oldest first, the RGB feature of each
// camera, then the point-cloud feature, then the low-dim feature.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "expert_config.h"
#include "layers.h"
#include "omnid_plugin.h"
#include "weight_loader.h"

namespace omnid::dp_native {

// ResNet-style backbone with GroupNorm, SpatialSoftmax keypoints and a linear head, on the centre
// crop of one u8 HWC image.
class RgbEncoder {
 public:
  RgbEncoder(const ExpertConfig& cfg, const WeightLoader& wl, const std::string& name);
  int out_dim() const { return feature_dim_; }
  // image: u8 [image_height, image_width, 3]; out: feature_dim floats.
  void forward(const uint8_t* image, float* out) const;

 private:
  struct Block {
    Conv2d conv1, conv2, down;
    GroupNorm gn1, gn2, down_gn;
    bool has_down = false;
  };
  int height_, width_, crop_h_, crop_w_, num_kp_, feature_dim_;
  Conv2d conv1_;
  GroupNorm gn1_;
  std::vector<Block> blocks_;
  Matrix kp_w_;  // [channels, num_kp]: the transposed 1x1 keypoint conv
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
