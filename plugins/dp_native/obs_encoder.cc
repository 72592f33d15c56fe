#include "obs_encoder.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace omnid::dp_native {
namespace {

int group_count(int channels) {
  return std::max(1, channels / 16);
}

// torch.linspace(-1, 1, n) in float32: the first half counts up from -1, the rest down from 1.
std::vector<float> linspace_pm1(int n) {
  std::vector<float> v(size_t(n), -1.0f);
  if (n == 1) return v;
  const float step = 2.0f / float(n - 1);
  for (int i = 0; i < n; ++i)
    v[size_t(i)] = i < n / 2 ? -1.0f + step * float(i) : 1.0f - step * float(n - 1 - i);
  return v;
}

}  // namespace

Backbone::Backbone(const std::vector<int>& widths, const WeightLoader& wl, const std::string& bb,
                   int in_channels) {
  conv1_.load(wl, bb + ".conv1", in_channels, widths[0], 3, 2, 1);
  gn1_.load(wl, bb + ".gn1", widths[0], group_count(widths[0]));
  int cin = widths[0];
  for (size_t i = 0; i < widths.size(); ++i) {
    const int w = widths[i], stride = i == 0 ? 1 : 2;
    const std::string p = bb + ".layers." + std::to_string(i);
    Block b;
    b.conv1.load(wl, p + ".conv1", cin, w, 3, stride, 1);
    b.gn1.load(wl, p + ".gn1", w, group_count(w));
    b.conv2.load(wl, p + ".conv2", w, w, 3, 1, 1);
    b.gn2.load(wl, p + ".gn2", w, group_count(w));
    b.has_down = stride != 1 || cin != w;
    if (b.has_down) {
      b.down.load(wl, p + ".downsample.0", cin, w, 1, stride, 0);
      b.down_gn.load(wl, p + ".downsample.1", w, group_count(w));
    }
    blocks_.push_back(std::move(b));
    cin = w;
  }
  out_channels_ = cin;
}

void Backbone::forward(Matrix x, int hh, int ww, Matrix* out, int* ho_out, int* wo_out) const {
  Matrix y, h, h2, sc, cols;
  conv1_.apply(x, hh, ww, &y, &cols);
  hh = conv1_.out_size(hh), ww = conv1_.out_size(ww);
  gn1_.apply(&y, hh * ww);
  relu_inplace(&y);
  std::swap(x, y);
  for (const Block& b : blocks_) {
    b.conv1.apply(x, hh, ww, &h, &cols);
    const int ho = b.conv1.out_size(hh), wo = b.conv1.out_size(ww);
    b.gn1.apply(&h, ho * wo);
    relu_inplace(&h);
    b.conv2.apply(h, ho, wo, &h2, &cols);
    b.gn2.apply(&h2, ho * wo);
    if (b.has_down) {
      b.down.apply(x, hh, ww, &sc, &cols);
      b.down_gn.apply(&sc, ho * wo);
      x = (h2 + sc).cwiseMax(0.0f);
    } else {
      x = (h2 + x).cwiseMax(0.0f);
    }
    hh = ho, ww = wo;
  }
  *out = std::move(x);
  *ho_out = hh;
  *wo_out = ww;
}

Matrix CropToFloat(const uint8_t* image, int height, int width, int crop_h, int crop_w) {
  const int top = (height - crop_h) / 2, left = (width - crop_w) / 2;
  Matrix x(3, Eigen::Index(crop_h) * crop_w);
  for (int r = 0; r < crop_h; ++r)
    for (int c = 0; c < crop_w; ++c) {
      const uint8_t* px = image + (size_t(top + r) * size_t(width) + size_t(left + c)) * 3;
      for (int ch = 0; ch < 3; ++ch) x(ch, r * crop_w + c) = float(px[ch]) / 255.0f;
    }
  return x;
}

Matrix CropToFloat(const uint8_t* image, const uint8_t* mask, int labels, int height, int width,
                   int crop_h, int crop_w) {
  Matrix rgb = CropToFloat(image, height, width, crop_h, crop_w);
  if (labels == 0) return rgb;
  Matrix x = Matrix::Zero(3 + labels, rgb.cols());
  x.topRows(3) = rgb;
  const int top = (height - crop_h) / 2, left = (width - crop_w) / 2;
  for (int r = 0; r < crop_h; ++r)
    for (int c = 0; c < crop_w; ++c) {
      const int label = mask[size_t(top + r) * size_t(width) + size_t(left + c)];
      if (label >= 1 && label <= labels) x(2 + label, r * crop_w + c) = 1.0f;
    }
  return x;
}

RgbEncoder::RgbEncoder(const ExpertConfig& cfg, const WeightLoader& wl, const std::string& name)
    : height_(cfg.rgb.image_height),
      width_(cfg.rgb.image_width),
      crop_h_(cfg.rgb.crop_height),
      crop_w_(cfg.rgb.crop_width),
      num_kp_(cfg.rgb.num_kp),
      feature_dim_(cfg.rgb.feature_dim),
      mask_labels_(cfg.rgb.mask_labels),
      hires_factor_(cfg.rgb.hires_factor),
      backbone_(cfg.rgb.backbone_widths, wl, name + ".backbone", 3 + cfg.rgb.mask_labels) {
  const int cin = backbone_.out_channels();
  if (hires_factor_ > 0) {
    hires_ = std::make_unique<Backbone>(cfg.rgb.hires_widths, wl, name + ".hires");
    const auto lw = wl.get(name + ".lateral.weight", {cin, hires_->out_channels(), 1, 1});
    lateral_.w =
        Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            lw.data(), cin, hires_->out_channels());
    const auto lb = wl.get(name + ".lateral.bias", {cin});
    lateral_.b = Eigen::Map<const Vector>(lb.data(), cin);
  }
  const auto kw = wl.get(name + ".pool.nets.weight", {num_kp_, cin, 1, 1});
  kp_w_ = Eigen::Map<const Matrix>(kw.data(), cin, num_kp_);
  const auto kb = wl.get(name + ".pool.nets.bias", {num_kp_});
  kp_b_ = Eigen::Map<const Eigen::RowVectorXf>(kb.data(), num_kp_);
  fc_.load(wl, name + ".fc", 2 * num_kp_, feature_dim_);
}

void RgbEncoder::forward(const uint8_t* image, const uint8_t* mask, const uint8_t* hires,
                         float* out) const {
  Matrix x;
  int hh = 0, ww = 0;
  backbone_.forward(CropToFloat(image, mask, mask_labels_, height_, width_, crop_h_, crop_w_),
                    crop_h_, crop_w_, &x, &hh, &ww);
  if (hires_) {
    // FPN-style: lateral(high-resolution map) + the low-resolution map upsampled (nearest).
    const int k = hires_factor_;
    Matrix y, f;
    int h2 = 0, w2 = 0;
    hires_->forward(CropToFloat(hires, k * height_, k * width_, k * crop_h_, k * crop_w_),
                    k * crop_h_, k * crop_w_, &y, &h2, &w2);
    lateral_.apply(y, &f);
    for (int r = 0; r < h2; ++r)
      for (int c = 0; c < w2; ++c) f.col(r * w2 + c) += x.col((r / k) * ww + c / k);
    x = std::move(f);
    hh = h2, ww = w2;
  }
  // SpatialSoftmax: logits [pixels, num_kp], softmax down each column.
  Matrix logits = x.transpose() * kp_w_;
  logits.rowwise() += kp_b_;
  const std::vector<float> xs = linspace_pm1(ww), ys = linspace_pm1(hh);
  Matrix kp(2 * num_kp_, 1);
  for (int k = 0; k < num_kp_; ++k) {
    auto col = logits.col(k).array();
    col = (col - col.maxCoeff()).exp();
    const float inv = 1.0f / col.sum();
    float ex = 0, ey = 0;
    for (int r = 0; r < hh; ++r)
      for (int c = 0; c < ww; ++c) {
        const float p = col(r * ww + c) * inv;
        ex += p * xs[size_t(c)];
        ey += p * ys[size_t(r)];
      }
    kp(2 * k, 0) = ex;
    kp(2 * k + 1, 0) = ey;
  }
  Matrix f;
  fc_.apply(kp, &f);
  std::copy(f.data(), f.data() + feature_dim_, out);
}

PointNetEncoder::PointNetEncoder(const ExpertConfig& cfg, const WeightLoader& wl,
                                 const std::string& name)
    : feature_dim_(cfg.pointcloud.feature_dim) {
  int cin = 3;
  const auto& ch = cfg.pointcloud.channels;
  for (size_t i = 0; i < ch.size(); ++i) {
    linear_.emplace_back();
    linear_.back().load(wl, name + ".mlp." + std::to_string(3 * i), cin, ch[i]);
    norm_.emplace_back();
    norm_.back().load(wl, name + ".mlp." + std::to_string(3 * i + 1), ch[i]);
    cin = ch[i];
  }
  proj_.load(wl, name + ".final_projection.0", cin, feature_dim_);
  proj_norm_.load(wl, name + ".final_projection.1", feature_dim_);
}

void PointNetEncoder::forward(const float* points, int64_t num_points, float* out) const {
  Matrix x = Eigen::Map<const Matrix>(points, 3, num_points), y;
  for (size_t i = 0; i < linear_.size(); ++i) {
    linear_[i].apply(x, &y);
    norm_[i].apply(&y);
    relu_inplace(&y);
    std::swap(x, y);
  }
  Matrix pooled = x.rowwise().maxCoeff(), f;
  proj_.apply(pooled, &f);
  proj_norm_.apply(&f);
  std::copy(f.data(), f.data() + feature_dim_, out);
}

LowDimEncoder::LowDimEncoder(const ExpertConfig& cfg, const WeightLoader& wl,
                             const std::string& name)
    : in_dim_(cfg.lowdim_dim()) {
  int cin = in_dim_;
  for (size_t i = 0; i < cfg.lowdim.mlp_sizes.size(); ++i) {
    layers_.emplace_back();
    layers_.back().load(wl, name + ".net." + std::to_string(2 * i), cin, cfg.lowdim.mlp_sizes[i]);
    cin = cfg.lowdim.mlp_sizes[i];
  }
  out_dim_ = cin;
}

void LowDimEncoder::forward(const Matrix& x, Matrix* y) const {
  Matrix h = x;
  for (size_t i = 0; i < layers_.size(); ++i) {
    layers_[i].apply(h, y);
    if (i + 1 < layers_.size()) {
      relu_inplace(y);
      std::swap(h, *y);
    }
  }
}

}  // namespace omnid::dp_native
