// BevEncoder: OmniD's image-based bird's-eye-view encoder (training/omnid_train/bev.py is the
// reference; docs/training.md, "BEV expert", lists every tensor). Per frame: every view through
// one shared GroupNorm ResNet, a grid of BEV queries whose height anchors are projected into every
// view with that frame's intrinsics and extrinsics, deformable cross-attention (bilinear samples
// around the projections, softmax over views x points, zero outside a map, averaged over the
// anchors some view sees), FFN, LayerNorms, then convolutions and a linear head.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "expert_config.h"
#include "layers.h"
#include "obs_encoder.h"
#include "weight_loader.h"

namespace omnid::dp_native {

// Where one anchor lands in one view: its normalized image position and whether the view sees it
// (in front of the camera and inside the image).
struct Projection {
  float u = 0, v = 0;
  bool valid = false;
};

// camera: fx fy cx cy of a width x height image, then the row-major 4x4 world-from-camera.
Projection ProjectPoint(const float* camera, const std::array<float, 3>& point, int width,
                        int height);

// Bilinear sample of channels [c0, c0 + n) of a [channels, h * w] map (pixels row-major) at the
// normalized position (u, v), align_corners=False (pixel = u * w - 0.5), zero outside the map:
// out += weight * sample.
void BilinearAccumulate(const Matrix& map, int h, int w, int c0, int n, float u, float v,
                        float weight, float* out);

class BevEncoder {
 public:
  BevEncoder(const ExpertConfig& cfg, const WeightLoader& wl, const std::string& name);
  int out_dim() const { return feature_dim_; }
  int views() const { return views_; }
  // One view's value map: the shared backbone and the value projection of its centre crop,
  // [value_dim, Hf * Wf]. Independent per view, so callers may compute the views in parallel.
  struct ViewValue {
    Matrix value;
    int hf = 0, wf = 0;
  };
  ViewValue view_value(const uint8_t* image) const;
  std::vector<ViewValue> view_values(const std::vector<const uint8_t*>& images) const;
  // images[v]: u8 [image_height, image_width, 3]; cameras[v]: 20 floats for that image (as the
  // server's CAMERA input); out: feature_dim floats.
  void forward(const std::vector<const uint8_t*>& images, const std::vector<const float*>& cameras,
               float* out) const;
  // The same from the views' value maps (view_value of each image, in `cameras` order).
  void forward(const std::vector<ViewValue>& values, const std::vector<const float*>& cameras,
               float* out) const;
  // The BEV map [query_dim, ny * nx] before the reduction (for tests and pictures).
  Matrix bev(const std::vector<const uint8_t*>& images,
             const std::vector<const float*>& cameras) const;
  Matrix bev(const std::vector<ViewValue>& values, const std::vector<const float*>& cameras) const;

 private:
  struct Block {
    Linear offsets, weights, out, ffn0, ffn2, in_proj, out_proj;
    LayerNorm norm1, norm2, norm3;
  };
  void cross_attention(const Block& b, const Matrix& qp, const std::vector<ViewValue>& values,
                       const std::vector<std::vector<Projection>>& proj, Matrix* out) const;
  void self_attention(const Block& b, const Matrix& q, const Matrix& pos, Matrix* out) const;

  ExpertConfig::Bev cfg_;
  int views_ = 0, feature_dim_ = 0, queries_ = 0;
  Backbone backbone_;
  Linear value_;                               // the 1x1 value conv as a Linear over pixels
  Matrix query_embed_;                         // [query_dim, Q]
  std::vector<std::array<float, 3>> anchors_;  // Q * A world points, q-major
  std::vector<Block> blocks_;
  std::vector<Conv2d> reduce_;
  std::vector<Vector> reduce_bias_;
  std::vector<GroupNorm> reduce_norm_;
  Linear fc_;
  int reduce_h_ = 0, reduce_w_ = 0;
};

}  // namespace omnid::dp_native
