// The `dp_native` expert: a Diffusion Policy expert exported by omnid_train (expert.yaml +
// weights.safetensors), run in C++ with Eigen. docs/training.md defines the network; README.md
// beside this file describes the condition layout and threading.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iterator>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "bev_encoder.h"
#include "dit.h"
#include "expert_config.h"
#include "isa_dispatch.h"
#include "obs_encoder.h"
#include "omnid_plugin.hpp"
#include "thread_pool.h"
#include "unet.h"

namespace omnid::dp_native {
namespace {

using omnid::sdk::InvalidArgument;

// Min-max normalization to [-1, 1] as omnid_train computes it in float32.
void scale_offset(const MinMax& m, std::vector<float>* scale, std::vector<float>* offset) {
  for (size_t i = 0; i < m.min.size(); ++i) {
    const float range = m.max[i] - m.min[i];
    const bool flat = range < 1e-4f;
    const float s = flat ? 1.0f : 2.0f / range;
    scale->push_back(s);
    offset->push_back(flat ? -m.min[i] : -1.0f - s * m.min[i]);
  }
}

std::string shape_of(const omnid_tensor& t) {
  std::string s = "[";
  for (int32_t i = 0; i < t.ndim; ++i) s += (i ? ", " : "") + std::to_string(t.shape[i]);
  return s + "]";
}

// Checks that `t` is `dtype` with shape [batch, steps, dims...].
void expect(const omnid_tensor& t, int32_t dtype, const std::vector<int64_t>& shape) {
  bool ok = t.dtype == dtype && t.ndim == int32_t(shape.size()) && t.data != nullptr;
  for (size_t i = 0; ok && i < shape.size(); ++i) ok = t.shape[i] == shape[i];
  if (ok) return;
  std::string want = dtype == OMNID_DTYPE_U8 ? "u8 [" : "f32 [";
  for (size_t i = 0; i < shape.size(); ++i) want += (i ? ", " : "") + std::to_string(shape[i]);
  throw InvalidArgument(std::string(t.name ? t.name : "?") + ": expected " + want + "], got " +
                        (t.dtype == OMNID_DTYPE_U8 ? "u8 " : "f32 ") + shape_of(t));
}

int thread_count() {
  if (const char* env = std::getenv("OMNID_DP_NATIVE_THREADS")) {
    const int n = std::atoi(env);
    if (n > 0) return n;
  }
  const unsigned hw = std::thread::hardware_concurrency();
  return int(std::clamp(hw, 1u, 2u));
}

// One pool for every expert of the process, as one intra-op pool serves a PyTorch process. With a
// pool per expert a loaded server ran more pool threads than cores (each expert's worker beside
// the server's encode and engine threads) and its latency tail grew; a call that finds the shared
// pool busy runs alone on its own thread.
ThreadPool& shared_pool() {
  static ThreadPool pool(thread_count());
  return pool;
}

class DpNativeExpert final : public omnid::sdk::Expert {
 public:
  explicit DpNativeExpert(const omnid_create_args& args)
      : cfg_(ExpertConfig::Load(args.config_path ? args.config_path : "",
                                args.model_dir ? args.model_dir : "")),
        pool_(shared_pool()) {
    const auto weights_path = (std::filesystem::path(cfg_.dir) / cfg_.weights).string();
    const SafetensorsFile file = SafetensorsFile::Read(weights_path);
    const bool bf16 = cfg_.precision == "bf16";
    const WeightLoader enc(file, cfg_.encoder_prefix, bf16), unet(file, cfg_.unet_prefix, bf16);
    step_dim_ = build_encoders(enc);
    const int obs_dim = step_dim_ * cfg_.n_obs_steps;
    if (cfg_.cond_dim >= 0 && cfg_.cond_dim != obs_dim)
      throw std::runtime_error(cfg_.file + ": key 'cond_dim' is " + std::to_string(cfg_.cond_dim) +
                               " but the encoders give " + std::to_string(obs_dim));
    if (cfg_.backbone == "transformer")
      unet_ = std::make_unique<DiT1D>(cfg_, unet, obs_dim);
    else
      unet_ = std::make_unique<ConditionalUnet1D>(cfg_, unet, obs_dim);
    for (const WeightLoader* wl : {&enc, &unet}) {
      const auto extra = wl->unused();
      if (!extra.empty())
        throw std::runtime_error(weights_path + ": " + std::to_string(extra.size()) +
                                 " tensors the network described in " + cfg_.file +
                                 " does not have, e.g. '" + extra.front() + "'");
    }
    cond_dim_ = obs_dim + unet_->film_dim();

    if (cfg_.lowdim.use_proprio) scale_offset(cfg_.proprio_norm, &low_scale_, &low_offset_);
    for (const auto& m : cfg_.extra_norm) scale_offset(m, &low_scale_, &low_offset_);
    declare_inputs();

    fill_info();
  }

  // The observation encoders the config names; returns the features per observation step.
  int build_encoders(const WeightLoader& enc) {
    int step_dim = 0;
    if (cfg_.has_rgb()) {
      for (const auto& cam : cfg_.cameras) {
        rgb_.emplace_back(cfg_, enc, "rgb." + cam);
        step_dim += rgb_.back().out_dim();
      }
    }
    if (cfg_.has_bev()) {
      bev_ = std::make_unique<BevEncoder>(cfg_, enc, "bev");
      step_dim += bev_->out_dim();
    }
    if (cfg_.has_points()) {
      points_ = std::make_unique<PointNetEncoder>(cfg_, enc, "points");
      step_dim += points_->out_dim();
    }
    if (cfg_.lowdim_dim() > 0) {
      lowdim_ = std::make_unique<LowDimEncoder>(cfg_, enc, "lowdim");
      step_dim += lowdim_->out_dim();
    }
    return step_dim;
  }

  void fill_info() {
    info_.modality = cfg_.modality.c_str();
    info_.action_dim = cfg_.action_dim;
    info_.horizon = cfg_.horizon;
    info_.n_obs_steps = cfg_.n_obs_steps;
    info_.n_action_steps = cfg_.n_action_steps;
    info_.dt = cfg_.dt;
    info_.cond_dim = cond_dim_;
    info_.schedule = cfg_.schedule;
    info_.action_min = cfg_.action_norm.min.data();
    info_.action_max = cfg_.action_norm.max.data();
    info_.n_inputs = int32_t(specs_.size());
    info_.inputs = specs_.data();
    info_.family = cfg_.family.family;
    info_.noise = {cfg_.family.sigma_min, cfg_.family.sigma_max, cfg_.family.sigma_data,
                   cfg_.family.rho};
    // Every step's features depend on that step alone (docs/training.md, "Condition vector").
    info_.frame_dim = step_dim_;
  }

  const omnid_expert_info& info() const override { return info_; }

  void encode(const omnid_observation_batch& obs, float* out_cond) override {
    if (obs.batch <= 0) return;
    if (obs.n_steps != cfg_.n_obs_steps)
      throw InvalidArgument("expected " + std::to_string(cfg_.n_obs_steps) +
                            " observation steps, got " + std::to_string(obs.n_steps));
    combine(features(obs, cfg_.n_obs_steps), out_cond);
  }

  void encode_frame(const omnid_observation_batch& obs, float* out_frames) override {
    if (obs.batch <= 0) return;
    if (obs.n_steps != 1)
      throw InvalidArgument("encode_frame: expected 1 observation step, got " +
                            std::to_string(obs.n_steps));
    const Matrix f = features(obs, 1);
    Eigen::Map<Matrix>(out_frames, step_dim_, obs.batch) = f;
  }

  void combine_frames(int64_t batch, const float* frames, float* out_cond) override {
    if (batch <= 0) return;
    const Eigen::Index rows = Eigen::Index(step_dim_) * cfg_.n_obs_steps;
    combine(Eigen::Map<const Matrix>(frames, rows, batch), out_cond);
  }

  void predict(int64_t batch, const float* x_t, const int64_t* t, const float* cond,
               float* out) override {
    if (cfg_.family.family != OMNID_FAMILY_DDPM)
      throw omnid::sdk::Unsupported("predict: this expert is of the " + family_name() +
                                    " family (predict_level)");
    std::vector<float> tf(size_t(std::max<int64_t>(batch, 0)));
    for (int64_t b = 0; b < batch; ++b) tf[size_t(b)] = float(t[b]);
    run_unet(batch, x_t, tf.data(), cond, out);
  }

  // edm / consistency: D(x, sigma) = c_skip x + c_out F(c_in x, c_noise); flow: the velocity
  // F(x, time_scale t). In float32, as omnid_train computes the scalings (families.py).
  void predict_level(int64_t batch, const float* x, const float* level, const float* cond,
                     float* out) override {
    const auto& f = cfg_.family;
    if (f.family == OMNID_FAMILY_DDPM)
      throw omnid::sdk::Unsupported("predict_level: this expert is of the ddpm family");
    if (batch <= 0) return;
    const int64_t n = int64_t(cfg_.horizon) * cfg_.action_dim;
    const size_t rows = static_cast<size_t>(batch);
    std::vector<float> c_noise(rows), skip(rows), cout(rows);
    std::vector<float> xin(x, x + batch * n);
    for (int64_t b = 0; b < batch; ++b) {
      const float s = level[b];
      if (!std::isfinite(s) || (f.family != OMNID_FAMILY_FLOW && !(s > 0)))
        throw InvalidArgument("predict_level: noise level " + std::to_string(s) + " of row " +
                              std::to_string(b) + " is outside the family's domain");
      if (f.family == OMNID_FAMILY_FLOW) {
        c_noise[size_t(b)] = f.time_scale * s;
        continue;
      }
      const float sd = f.sigma_data;
      const float c_in = 1.0f / std::sqrt(s * s + sd * sd);
      c_noise[size_t(b)] = f.noise_scale * std::log(s) + f.noise_offset;
      if (f.family == OMNID_FAMILY_CONSISTENCY) {
        const float d = s - f.sigma_min;
        skip[size_t(b)] = sd * sd / (d * d + sd * sd);
        cout[size_t(b)] = d * sd / std::sqrt(s * s + sd * sd);
      } else {
        skip[size_t(b)] = sd * sd / (s * s + sd * sd);
        cout[size_t(b)] = s * sd / std::sqrt(s * s + sd * sd);
      }
      for (int64_t i = 0; i < n; ++i) xin[size_t(b * n + i)] *= c_in;
    }
    run_unet(batch, xin.data(), c_noise.data(), cond, out);
    if (f.family == OMNID_FAMILY_FLOW) return;
    for (int64_t b = 0; b < batch; ++b)
      for (int64_t i = 0; i < n; ++i)
        out[b * n + i] = skip[size_t(b)] * x[b * n + i] + cout[size_t(b)] * out[b * n + i];
  }

  // The vector-Jacobian product of predict / predict_level with respect to x (ABI 1.4): the
  // network's backward pass (unet.cc, dit.cc) through the family's scalings.
  void vjp(int64_t batch, const float* x, const float* level, const float* cond,
           const float* cotangent, float* out_grad) override {
    if (batch <= 0) return;
    const auto& f = cfg_.family;
    const int64_t n = int64_t(cfg_.horizon) * cfg_.action_dim;
    const size_t rows = static_cast<size_t>(batch);
    std::vector<float> c_noise(level, level + batch), c_in(rows, 1.0f), skip(rows, 0.0f),
        cout(rows, 1.0f);
    std::vector<float> xin(x, x + batch * n), cot(cotangent, cotangent + batch * n);
    for (int64_t b = 0; b < batch; ++b) {
      const float s = level[b];
      if (!std::isfinite(s) ||
          (f.family != OMNID_FAMILY_FLOW && f.family != OMNID_FAMILY_DDPM && !(s > 0)))
        throw InvalidArgument("vjp: noise level " + std::to_string(s) + " of row " +
                              std::to_string(b) + " is outside the family's domain");
      if (f.family == OMNID_FAMILY_FLOW) c_noise[size_t(b)] = f.time_scale * s;
      if (f.family != OMNID_FAMILY_EDM && f.family != OMNID_FAMILY_CONSISTENCY) continue;
      const float sd = f.sigma_data, d = f.family == OMNID_FAMILY_CONSISTENCY ? s - f.sigma_min : s;
      c_in[size_t(b)] = 1.0f / std::sqrt(s * s + sd * sd);
      c_noise[size_t(b)] = f.noise_scale * std::log(s) + f.noise_offset;
      skip[size_t(b)] = sd * sd / (d * d + sd * sd);
      cout[size_t(b)] = d * sd / std::sqrt(s * s + sd * sd);
      for (int64_t i = 0; i < n; ++i) {
        xin[size_t(b * n + i)] *= c_in[size_t(b)];
        cot[size_t(b * n + i)] *= cout[size_t(b)];
      }
    }
    const int64_t chunks = std::min<int64_t>(pool_.size(), batch);
    const int64_t per = (batch + chunks - 1) / chunks;
    pool_.run(int(chunks), [&](int c) {
      const int64_t begin = c * per, m = std::min(batch, begin + per) - begin;
      if (m <= 0) return;
      unet_->vjp(m, xin.data() + begin * n, c_noise.data() + begin, cond + begin * cond_dim_,
                 cond_dim_, cot.data() + begin * n, out_grad + begin * n);
    });
    for (int64_t b = 0; b < batch; ++b)  // D = skip x + cout F(c_in x): skip + c_in cout J^T
      for (int64_t i = 0; i < n; ++i)
        out_grad[b * n + i] =
            skip[size_t(b)] * cotangent[b * n + i] + c_in[size_t(b)] * out_grad[b * n + i];
  }

 private:
  std::string family_name() const {
    switch (cfg_.family.family) {
      case OMNID_FAMILY_EDM: return "edm";
      case OMNID_FAMILY_CONSISTENCY: return "consistency";
      case OMNID_FAMILY_FLOW: return "flow";
      default: return "ddpm";
    }
  }

  // The condition from step features [step_dim * steps, batch]: the features, then the
  // observation half of every FiLM projection.
  void combine(const Matrix& feats, float* out_cond) const {
    Matrix film;
    unet_->film_from_obs(feats, &film);
    Eigen::Map<Matrix> cond(out_cond, cond_dim_, feats.cols());
    cond.topRows(feats.rows()) = feats;
    cond.bottomRows(film.rows()) = film;
  }

  void run_unet(int64_t batch, const float* x, const float* t, const float* cond,
                float* out) const {
    if (batch <= 0) return;
    // Rows are independent, so contiguous chunks of rows go to the pool's threads.
    const int64_t chunks = std::min<int64_t>(pool_.size(), batch);
    const int64_t per = (batch + chunks - 1) / chunks;
    const int64_t row_size = int64_t(cfg_.horizon) * cfg_.action_dim;
    pool_.run(int(chunks), [&](int c) {
      const int64_t begin = c * per, n = std::min(batch, begin + per) - begin;
      if (n <= 0) return;
      unet_->forward(n, x + begin * row_size, t + begin, cond + begin * cond_dim_, cond_dim_,
                     out + begin * row_size);
    });
  }

  // The tensors `features` reads, checked against the config's shapes.
  struct FeatureInputs {
    std::vector<const uint8_t*> images, masks, hires;  // per rgb camera
    const float* cloud = nullptr;
    std::vector<const uint8_t*> bev_images;  // per bev camera: the image ...
    std::vector<const float*> bev_cameras;   // ... and intrinsics + extrinsics (20 floats)
  };

  FeatureInputs gather_inputs(const omnid_observation_batch& obs, int steps) const {
    const int64_t batch = obs.batch;
    FeatureInputs in;
    const int hk = cfg_.rgb.hires_factor;
    const int h = cfg_.rgb.image_height, w = cfg_.rgb.image_width;
    for (size_t c = 0; c < rgb_.size(); ++c) {
      const omnid_tensor& t = omnid::sdk::input(obs, cfg_.cameras[c] + "_rgb");
      expect(t, OMNID_DTYPE_U8, {batch, steps, h, w, 3});
      in.images.push_back(static_cast<const uint8_t*>(t.data));
      if (hk > 0) {
        const omnid_tensor& t2 = omnid::sdk::input(obs, cfg_.cameras[c] + "_rgb_hi");
        expect(t2, OMNID_DTYPE_U8, {batch, steps, hk * h, hk * w, 3});
        in.hires.push_back(static_cast<const uint8_t*>(t2.data));
      }
      if (cfg_.rgb.mask_labels > 0) {
        const omnid_tensor& m = omnid::sdk::input(obs, cfg_.cameras[c] + "_mask");
        expect(m, OMNID_DTYPE_U8, {batch, steps, h, w});
        in.masks.push_back(static_cast<const uint8_t*>(m.data));
      }
    }
    if (points_) {
      const omnid_tensor& t = omnid::sdk::input(obs, "pointcloud");
      expect(t, OMNID_DTYPE_F32, {batch, steps, int64_t(cfg_.pointcloud.num_points), 3});
      in.cloud = static_cast<const float*>(t.data);
    }
    // A BEV expert reads every view's image and camera (intrinsics + extrinsics) per frame.
    const int bh = cfg_.bev.image_height, bw = cfg_.bev.image_width;
    for (size_t c = 0; bev_ && c < cfg_.cameras.size(); ++c) {
      const omnid_tensor& t = omnid::sdk::input(obs, cfg_.cameras[c] + "_rgb");
      expect(t, OMNID_DTYPE_U8, {batch, steps, bh, bw, 3});
      in.bev_images.push_back(static_cast<const uint8_t*>(t.data));
      const omnid_tensor& k = omnid::sdk::input(obs, cfg_.cameras[c] + "_camera");
      expect(k, OMNID_DTYPE_F32, {batch, steps, 20});
      in.bev_cameras.push_back(static_cast<const float*>(k.data));
    }
    return in;
  }

  const uint8_t* bev_image(const FeatureInputs& in, size_t view, int64_t frame) const {
    return in.bev_images[view] +
           size_t(frame) * size_t(cfg_.bev.image_height) * size_t(cfg_.bev.image_width) * 3;
  }

  // One BEV frame's features into dst; `values` holds its views' value maps when they were
  // computed ahead (else they are computed here).
  void bev_frame(const FeatureInputs& in, int64_t frame, std::vector<BevEncoder::ViewValue> values,
                 float* dst) const {
    std::vector<const float*> cam;
    for (size_t c = 0; c < in.bev_cameras.size(); ++c)
      cam.push_back(in.bev_cameras[c] + frame * 20);
    if (values.empty())
      for (size_t c = 0; c < in.bev_images.size(); ++c)
        values.push_back(bev_->view_value(bev_image(in, c, frame)));
    bev_->forward(values, cam, dst);
  }

  // Step features of `steps` observation steps per row: [step_dim * steps, batch].
  Matrix features(const omnid_observation_batch& obs, int steps) const {
    const int64_t batch = obs.batch;
    // Every piece of work writes one step feature slice of one row of `feats` [obs_dim, batch].
    Matrix feats(Eigen::Index(step_dim_) * steps, batch);
    struct Task {
      int kind;  // 0 rgb, 1 points, 2 bev
      int index;
      int64_t row;
      int step;
    };
    const FeatureInputs in = gather_inputs(obs, steps);
    const int hk = cfg_.rgb.hires_factor;
    const int64_t np = cfg_.pointcloud.num_points;
    // With fewer BEV frames than threads (a session's one new frame), a frame is two phases:
    // every view's backbone as its own task, so the frame's views spread over the threads, then
    // the frame's attention. With more frames, one task per frame keeps each view's value map in
    // cache between the two (storing them all first was slower at batch 16).
    const bool split_views = bev_ && batch * steps < pool_.size();
    const int bev_views = split_views ? bev_->views() : 0;
    std::vector<BevEncoder::ViewValue> bev_values(size_t(batch * steps * bev_views));
    if (split_views) {
      pool_.run(int(bev_values.size()), [&](int i) {
        bev_values[size_t(i)] =
            bev_->view_value(bev_image(in, size_t(i % bev_views), i / bev_views));
      });
    }
    std::vector<Task> tasks;
    for (int64_t b = 0; b < batch; ++b)
      for (int s = 0; s < steps; ++s) {
        for (size_t c = 0; c < rgb_.size(); ++c) tasks.push_back({0, int(c), b, s});
        if (bev_) tasks.push_back({2, 0, b, s});
        if (points_) tasks.push_back({1, 0, b, s});
      }
    const int rgb_dim = int(rgb_.size()) * cfg_.rgb.feature_dim,
              bev_dim = bev_ ? bev_->out_dim() : 0;
    const size_t pixels = size_t(cfg_.rgb.image_height) * size_t(cfg_.rgb.image_width);
    pool_.run(int(tasks.size()), [&](int i) {
      const Task& k = tasks[size_t(i)];
      float* dst = feats.col(k.row).data() + k.step * step_dim_;
      const int64_t frame = k.row * steps + k.step;
      if (k.kind == 0) {
        const size_t c = size_t(k.index);
        rgb_[c].forward(
            in.images[c] + size_t(frame) * pixels * 3,
            in.masks.empty() ? nullptr : in.masks[c] + size_t(frame) * pixels,
            in.hires.empty() ? nullptr : in.hires[c] + size_t(frame) * pixels * 3 * size_t(hk * hk),
            dst + k.index * cfg_.rgb.feature_dim);
      } else if (k.kind == 2) {
        std::vector<BevEncoder::ViewValue> values;
        if (split_views)
          values.assign(std::make_move_iterator(bev_values.begin() + frame * bev_views),
                        std::make_move_iterator(bev_values.begin() + (frame + 1) * bev_views));
        bev_frame(in, frame, std::move(values), dst + rgb_dim);
      } else {
        points_->forward(in.cloud + frame * np * 3, np, dst + rgb_dim + bev_dim);
      }
    });
    if (lowdim_) encode_lowdim(obs, steps, &feats);
    return feats;
  }

  void add_input(const std::string& name, const std::string& camera, omnid_input_spec s) {
    input_names_.push_back(name);
    input_cameras_.push_back(camera);
    specs_.push_back(s);
  }

  static omnid_input_spec spec(int32_t kind, int height = 0, int width = 0) {
    omnid_input_spec s{};
    s.kind = kind;
    s.height = height;
    s.width = width;
    return s;
  }

  void declare_image_inputs() {
    for (const auto& cam : cfg_.cameras) {
      if (!cfg_.has_rgb()) break;
      const int h = cfg_.rgb.image_height, w = cfg_.rgb.image_width, k = cfg_.rgb.hires_factor;
      add_input(cam + "_rgb", cam, spec(OMNID_INPUT_RGB, h, w));
      if (k > 0) add_input(cam + "_rgb_hi", cam, spec(OMNID_INPUT_RGB, k * h, k * w));
      if (cfg_.rgb.mask_labels > 0) add_input(cam + "_mask", cam, spec(OMNID_INPUT_MASK, h, w));
    }
    for (const auto& cam : cfg_.cameras) {
      if (!cfg_.has_bev()) break;
      const int h = cfg_.bev.image_height, w = cfg_.bev.image_width;
      add_input(cam + "_rgb", cam, spec(OMNID_INPUT_RGB, h, w));
      add_input(cam + "_camera", cam, spec(OMNID_INPUT_CAMERA, h, w));
    }
  }

  void declare_inputs() {
    declare_image_inputs();
    if (cfg_.has_points()) {
      std::string cams;
      for (const auto& c : cfg_.cameras) cams += (cams.empty() ? "" : ",") + c;
      omnid_input_spec s = spec(OMNID_INPUT_POINTCLOUD);
      s.num_points = cfg_.pointcloud.num_points;
      for (int k = 0; k < 3; ++k) {
        s.bounds_min[k] = cfg_.pointcloud.bounds_min[size_t(k)];
        s.bounds_max[k] = cfg_.pointcloud.bounds_max[size_t(k)];
      }
      add_input("pointcloud", cams, s);
    }
    if (cfg_.lowdim.use_proprio) {
      omnid_input_spec s = spec(OMNID_INPUT_PROPRIO);
      s.length = cfg_.proprio_dim;
      add_input("proprio", "", s);
    }
    for (size_t i = 0; i < cfg_.lowdim.extra_keys.size(); ++i) {
      omnid_input_spec s = spec(OMNID_INPUT_EXTRA);
      s.length = cfg_.lowdim.extra_dims[i];
      add_input(cfg_.lowdim.extra_keys[i], "", s);
    }
    for (size_t i = 0; i < specs_.size(); ++i) {
      specs_[i].name = input_names_[i].c_str();
      specs_[i].camera = input_cameras_[i].empty() ? nullptr : input_cameras_[i].c_str();
    }
  }

  // Normalizes proprio and extra keys with the stored statistics and runs the low-dim MLP.
  void encode_lowdim(const omnid_observation_batch& obs, int steps, Matrix* feats) const {
    const int64_t batch = obs.batch;
    Matrix x(lowdim_->in_dim(), batch * steps);
    int row = 0;
    auto add = [&](const std::string& name, int len) {
      const omnid_tensor& t = omnid::sdk::input(obs, name);
      expect(t, OMNID_DTYPE_F32, {batch, steps, len});
      const auto* v = static_cast<const float*>(t.data);
      for (int64_t f = 0; f < batch * steps; ++f)
        for (int i = 0; i < len; ++i)
          x(row + i, f) =
              v[f * len + i] * low_scale_[size_t(row + i)] + low_offset_[size_t(row + i)];
      row += len;
    };
    if (cfg_.lowdim.use_proprio) add("proprio", cfg_.proprio_dim);
    for (size_t i = 0; i < cfg_.lowdim.extra_keys.size(); ++i)
      add(cfg_.lowdim.extra_keys[i], cfg_.lowdim.extra_dims[i]);
    Matrix y;
    lowdim_->forward(x, &y);
    const int offset = step_dim_ - lowdim_->out_dim();
    for (int64_t b = 0; b < batch; ++b)
      for (int s = 0; s < steps; ++s)
        feats->col(b).segment(s * step_dim_ + offset, lowdim_->out_dim()) = y.col(b * steps + s);
  }

  ExpertConfig cfg_;
  ThreadPool& pool_;
  std::vector<RgbEncoder> rgb_;
  std::unique_ptr<BevEncoder> bev_;
  std::unique_ptr<PointNetEncoder> points_;
  std::unique_ptr<LowDimEncoder> lowdim_;
  std::unique_ptr<NoiseNet> unet_;  // the U-Net or the diffusion transformer
  int step_dim_ = 0, cond_dim_ = 0;
  std::vector<float> low_scale_, low_offset_;
  std::vector<std::string> input_names_, input_cameras_;
  std::vector<omnid_input_spec> specs_;
  omnid_expert_info info_{};
};

}  // namespace
}  // namespace omnid::dp_native

#ifndef OMNID_DP_NATIVE_ISA_NAME
#define OMNID_DP_NATIVE_ISA_NAME "baseline"
#endif
#define OMNID_DP_NATIVE_VERSION "1.0.0+" OMNID_DP_NATIVE_ISA_NAME

#ifdef OMNID_DP_NATIVE_DISPATCH
// The baseline library: its own table, or the x86-64-v3 library's where the CPU runs it.
extern "C" OMNID_EXPORT const omnid_plugin* omnid_plugin_entry(void) {
  static const omnid_plugin own{OMNID_ABI_MAJOR,
                                OMNID_ABI_MINOR,
                                OMNID_PLUGIN_EXPERT,
                                "dp_native",
                                OMNID_DP_NATIVE_VERSION,
                                1,  // thread-safe, as the x86-64-v3 build (README.md)
                                &omnid::sdk::ExpertTable<omnid::dp_native::DpNativeExpert>::api,
                                nullptr};
  static const omnid_plugin* chosen = omnid::dp_native::choose_isa(&own);
  return chosen;
}
#else
OMNID_EXPERT_PLUGIN(omnid::dp_native::DpNativeExpert, "dp_native", OMNID_DP_NATIVE_VERSION, 1)
#endif
