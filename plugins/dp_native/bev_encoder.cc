#include "bev_encoder.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace omnid::dp_native {
namespace {

constexpr float kEpsZ = 1e-3f;

int group_count(int channels) {
  return std::max(1, channels / 16);
}

// Softmax of the logits at idx (in place into probs).
void Softmax(const std::vector<float>& logits, std::vector<float>* probs) {
  probs->resize(logits.size());
  if (logits.empty()) return;
  const float m = *std::max_element(logits.begin(), logits.end());
  float sum = 0;
  for (size_t i = 0; i < logits.size(); ++i) sum += (*probs)[i] = std::exp(logits[i] - m);
  for (float& p : *probs) p /= sum;
}

}  // namespace

Projection ProjectPoint(const float* cam, const std::array<float, 3>& X, int width, int height) {
  // camera_from_world = inverse of [R t; 0 1]: p = R^T (X - t).
  const float* e = cam + 4;
  const float d[3] = {X[0] - e[3], X[1] - e[7], X[2] - e[11]};
  float p[3];
  for (int i = 0; i < 3; ++i)
    p[i] = e[0 * 4 + i] * d[0] + e[1 * 4 + i] * d[1] + e[2 * 4 + i] * d[2];
  Projection out;
  const float z = p[2], safe = z > kEpsZ ? z : 1.0f;
  const float u = cam[0] * p[0] / safe + cam[2], v = cam[1] * p[1] / safe + cam[3];
  out.u = (u + 0.5f) / float(width);
  out.v = (v + 0.5f) / float(height);
  out.valid = z > kEpsZ && out.u >= 0 && out.u <= 1 && out.v >= 0 && out.v <= 1;
  return out;
}

void BilinearAccumulate(const Matrix& map, int h, int w, int c0, int n, float u, float v,
                        float weight, float* out) {
  // grid_sample's arithmetic: g = 2u - 1, ix = ((g + 1) w - 1) / 2.
  const float ix = ((2.0f * u - 1.0f + 1.0f) * float(w) - 1.0f) / 2.0f;
  const float iy = ((2.0f * v - 1.0f + 1.0f) * float(h) - 1.0f) / 2.0f;
  const float x0f = std::floor(ix), y0f = std::floor(iy);
  const int x0 = int(x0f), y0 = int(y0f);
  const float fx = ix - x0f, fy = iy - y0f;
  const int xs[2] = {x0, x0 + 1}, ys[2] = {y0, y0 + 1};
  const float wx[2] = {1.0f - fx, fx}, wy[2] = {1.0f - fy, fy};
  for (int a = 0; a < 2; ++a) {
    if (ys[a] < 0 || ys[a] >= h) continue;
    for (int b = 0; b < 2; ++b) {
      if (xs[b] < 0 || xs[b] >= w) continue;
      const float k = weight * wy[a] * wx[b];
      const float* px = map.data() + Eigen::Index(ys[a] * w + xs[b]) * map.rows() + c0;
      for (int c = 0; c < n; ++c) out[c] += k * px[c];
    }
  }
}

// Anchor a of query q = j * nx + i at (x_i, y_j, z_a), cell centres, in float32 as the reference.
static std::vector<std::array<float, 3>> Anchors(const ExpertConfig::Bev& b) {
  std::vector<std::array<float, 3>> anchors;
  auto at = [](float lo, float hi, int k, int count) {
    return lo + (float(k) + 0.5f) * (hi - lo) / float(count);
  };
  for (int j = 0; j < b.ny; ++j)
    for (int i = 0; i < b.nx; ++i)
      for (int a = 0; a < b.anchors; ++a)
        anchors.push_back({at(b.bounds_min[0], b.bounds_max[0], i, b.nx),
                           at(b.bounds_min[1], b.bounds_max[1], j, b.ny),
                           at(b.bounds_min[2], b.bounds_max[2], a, b.anchors)});
  return anchors;
}

BevEncoder::BevEncoder(const ExpertConfig& cfg, const WeightLoader& wl, const std::string& name)
    : cfg_(cfg.bev),
      views_(int(cfg.cameras.size())),
      feature_dim_(cfg.bev.feature_dim),
      queries_(cfg.bev.nx * cfg.bev.ny),
      backbone_(cfg.bev.backbone_widths, wl, name + ".backbone") {
  const auto& b = cfg_;
  const int d = b.query_dim, vd = b.value_dim, C = backbone_.out_channels();
  const auto vw = wl.get(name + ".value.weight", {vd, C, 1, 1});
  value_.w = Eigen::Map<const Matrix>(vw.data(), C, vd).transpose();
  const auto vb = wl.get(name + ".value.bias", {vd});
  value_.b = Eigen::Map<const Vector>(vb.data(), vd);
  const auto qe = wl.get(name + ".query_embed", {queries_, d});
  query_embed_ = Eigen::Map<const Matrix>(qe.data(), d, queries_);
  const int n = b.heads * views_ * b.anchors * b.points;
  for (int i = 0; i < b.blocks; ++i) {
    const std::string p = name + ".blocks." + std::to_string(i);
    Block blk;
    blk.offsets.load(wl, p + ".cross.offsets", d, 2 * n);
    blk.weights.load(wl, p + ".cross.weights", d, n);
    blk.out.load(wl, p + ".cross.out", vd, d);
    blk.norm1.load(wl, p + ".norm1", d);
    if (b.self_attention) {
      const auto w = wl.get(p + ".self_attn.in_proj_weight", {3 * d, d});
      blk.in_proj.w = Eigen::Map<const Matrix>(w.data(), d, 3 * d).transpose();
      const auto bb = wl.get(p + ".self_attn.in_proj_bias", {3 * d});
      blk.in_proj.b = Eigen::Map<const Vector>(bb.data(), 3 * d);
      blk.out_proj.load(wl, p + ".self_attn.out_proj", d, d);
      blk.norm2.load(wl, p + ".norm2", d);
    }
    blk.ffn0.load(wl, p + ".ffn.0", d, b.ffn_dim);
    blk.ffn2.load(wl, p + ".ffn.2", b.ffn_dim, d);
    blk.norm3.load(wl, p + ".norm3", d);
    blocks_.push_back(std::move(blk));
  }
  int cin = d, hh = b.ny, ww = b.nx;
  for (size_t i = 0; i < b.reduce_channels.size(); ++i) {
    const int c = b.reduce_channels[i];
    const std::string p = name + ".reduce." + std::to_string(3 * i);
    reduce_.emplace_back();
    reduce_.back().load(wl, p, cin, c, 3, 2, 1);
    const auto rb = wl.get(p + ".bias", {c});
    reduce_bias_.emplace_back(Eigen::Map<const Vector>(rb.data(), c));
    reduce_norm_.emplace_back();
    reduce_norm_.back().load(wl, name + ".reduce." + std::to_string(3 * i + 1), c, group_count(c));
    hh = reduce_.back().out_size(hh), ww = reduce_.back().out_size(ww);
    cin = c;
  }
  reduce_h_ = hh, reduce_w_ = ww;
  fc_.load(wl, name + ".fc", cin * hh * ww, feature_dim_);
  anchors_ = Anchors(b);
}

void BevEncoder::cross_attention(const Block& blk, const Matrix& qp,
                                 const std::vector<ViewValue>& values,
                                 const std::vector<std::vector<Projection>>& proj,
                                 Matrix* out) const {
  const int H = cfg_.heads, V = views_, A = cfg_.anchors, P = cfg_.points, vd = cfg_.value_dim,
            dh = vd / H;
  Matrix off, lg;
  blk.offsets.apply(qp, &off);
  blk.weights.apply(qp, &lg);
  Matrix acc = Matrix::Zero(vd, queries_);
  std::vector<float> logits, probs;
  std::vector<std::pair<int, int>> picked;  // (view, point) of each logit
  for (int q = 0; q < queries_; ++q) {
    int seen = 0;
    for (int a = 0; a < A; ++a) {
      bool any = false;
      for (int v = 0; v < V; ++v) any = any || proj[size_t(v)][size_t(q * A + a)].valid;
      seen += any ? 1 : 0;
    }
    if (seen == 0) continue;  // no view sees any anchor of this query
    for (int h = 0; h < H; ++h)
      for (int a = 0; a < A; ++a) {
        logits.clear();
        picked.clear();
        for (int v = 0; v < V; ++v) {
          if (!proj[size_t(v)][size_t(q * A + a)].valid) continue;
          for (int p = 0; p < P; ++p) {
            logits.push_back(lg(((h * V + v) * A + a) * P + p, q));
            picked.emplace_back(v, p);
          }
        }
        Softmax(logits, &probs);
        for (size_t k = 0; k < picked.size(); ++k) {
          const auto [v, p] = picked[k];
          const Projection& r = proj[size_t(v)][size_t(q * A + a)];
          const int o = (((h * V + v) * A + a) * P + p) * 2;
          const ViewValue& vv = values[size_t(v)];
          BilinearAccumulate(vv.value, vv.hf, vv.wf, h * dh, dh, r.u + off(o, q),
                             r.v + off(o + 1, q), probs[k] / float(seen),
                             acc.col(q).data() + h * dh);
        }
      }
  }
  blk.out.apply(acc, out);
}

void BevEncoder::self_attention(const Block& blk, const Matrix& q, const Matrix& pos,
                                Matrix* out) const {
  const int d = cfg_.query_dim, H = cfg_.heads, dh = d / H;
  const Matrix k_in = q + pos;
  Matrix qkv;
  blk.in_proj.apply(k_in, &qkv);  // rows [0, d): queries, [d, 2d): keys (both of q + pos)
  Matrix vals = blk.in_proj.w.bottomRows(d) * q;  // values from q itself
  vals.colwise() += blk.in_proj.b.tail(d);
  Matrix heads(d, queries_);
  const float scale = 1.0f / std::sqrt(float(dh));
  for (int h = 0; h < H; ++h) {
    const Matrix qh = qkv.middleRows(h * dh, dh) * scale, kh = qkv.middleRows(d + h * dh, dh);
    Matrix s = kh.transpose() * qh;  // [keys, queries]
    for (Eigen::Index c = 0; c < s.cols(); ++c) {
      auto col = s.col(c).array();
      col = (col - col.maxCoeff()).exp();
      col /= col.sum();
    }
    heads.middleRows(h * dh, dh).noalias() = vals.middleRows(h * dh, dh) * s;
  }
  blk.out_proj.apply(heads, out);
}

BevEncoder::ViewValue BevEncoder::view_value(const uint8_t* image) const {
  const auto& b = cfg_;
  ViewValue out;
  Matrix f;
  backbone_.forward(CropToFloat(image, b.image_height, b.image_width, b.crop_height, b.crop_width),
                    b.crop_height, b.crop_width, &f, &out.hf, &out.wf);
  value_.apply(f, &out.value);
  return out;
}

std::vector<BevEncoder::ViewValue> BevEncoder::view_values(
    const std::vector<const uint8_t*>& images) const {
  std::vector<ViewValue> values;
  for (int v = 0; v < views_; ++v) values.push_back(view_value(images[size_t(v)]));
  return values;
}

Matrix BevEncoder::bev(const std::vector<const uint8_t*>& images,
                       const std::vector<const float*>& cameras) const {
  return bev(view_values(images), cameras);
}

Matrix BevEncoder::bev(const std::vector<ViewValue>& values,
                       const std::vector<const float*>& cameras) const {
  const auto& b = cfg_;
  const int top = (b.image_height - b.crop_height) / 2, left = (b.image_width - b.crop_width) / 2;
  std::vector<std::vector<Projection>> proj(static_cast<size_t>(views_));
  for (int v = 0; v < views_; ++v) {
    float cam[20];
    std::copy(cameras[size_t(v)], cameras[size_t(v)] + 20, cam);
    cam[2] -= float(left);  // the crop moves the principal point
    cam[3] -= float(top);
    for (const auto& x : anchors_)
      proj[size_t(v)].push_back(ProjectPoint(cam, x, b.crop_width, b.crop_height));
  }
  Matrix q = query_embed_, t, u;
  for (const Block& blk : blocks_) {
    cross_attention(blk, q + query_embed_, values, proj, &t);
    q += t;
    blk.norm1.apply(&q);
    if (b.self_attention) {
      self_attention(blk, q, query_embed_, &t);
      q += t;
      blk.norm2.apply(&q);
    }
    blk.ffn0.apply(q, &t);
    relu_inplace(&t);
    blk.ffn2.apply(t, &u);
    q += u;
    blk.norm3.apply(&q);
  }
  return q;
}

void BevEncoder::forward(const std::vector<const uint8_t*>& images,
                         const std::vector<const float*>& cameras, float* out) const {
  forward(view_values(images), cameras, out);
}

void BevEncoder::forward(const std::vector<ViewValue>& values,
                         const std::vector<const float*>& cameras, float* out) const {
  Matrix x = bev(values, cameras), y, cols;
  int hh = cfg_.ny, ww = cfg_.nx;
  for (size_t i = 0; i < reduce_.size(); ++i) {
    reduce_[i].apply(x, hh, ww, &y, &cols);
    hh = reduce_[i].out_size(hh), ww = reduce_[i].out_size(ww);
    y.colwise() += reduce_bias_[i];
    reduce_norm_[i].apply(&y, hh * ww);
    relu_inplace(&y);
    std::swap(x, y);
  }
  // torch's flatten of [C, H, W] is channel-major: the transpose of our [C, H * W] layout.
  const Matrix flat = Eigen::Map<const Matrix>(Matrix(x.transpose()).data(), x.size(), 1);
  Matrix f;
  fc_.apply(flat, &f);
  std::copy(f.data(), f.data() + feature_dim_, out);
}

}  // namespace omnid::dp_native
