// The `gaussian` expert: the exact (MMSE) model output for action chunks distributed as
// N(mean, std^2 I) under the configured training schedule. It is the ABI's reference example and
// the tests' ground truth: sampling from it with any correct DDPM/DDIM sampler yields that
// Gaussian, and composing two of them with convex weights w, 1-w (equal std) yields a Gaussian
// with mean w*mean_a + (1-w)*mean_b.
//
// For x_t = sqrt(a) x_0 + sqrt(1-a) eps with x_0 ~ N(mu, s^2), a = alphas_cumprod[t]:
//   E[eps | x_t] = sqrt(1-a) (x_t - sqrt(a) mu) / (a s^2 + 1 - a)
//   E[x_0 | x_t] = mu + sqrt(a) s^2 (x_t - sqrt(a) mu) / (a s^2 + 1 - a)
//   E[v   | x_t] = sqrt(a) E[eps | x_t] - sqrt(1-a) E[x_0 | x_t]
//
// With `family` (ABI 1.1) the other families' exact model outputs, for x0 ~ N(mu, s^2):
//   edm          x = x0 + sigma n:          D(x, sigma) = mu + s^2 (x - mu) / (s^2 + sigma^2)
//   consistency  the probability-flow ODE's end at sigma_min (along it x - mu grows as
//                sqrt(s^2 + sigma^2)): f(x, sigma) = mu + (x - mu) sqrt((s^2 + sigma_min^2) /
//                (s^2 + sigma^2))
//   flow         x_t = (1 - t) x0 + t n, var_t = (1 - t)^2 s^2 + t^2:
//                v = E[n - x0 | x_t] = (t - (1 - t) s^2) (x_t - (1 - t) mu) / var_t - mu
// Each is affine in mu for a fixed s, so convex composition of experts with equal s gives the
// model of N(sum w_i mu_i, s^2) in every family (tests pin the sampled law).
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <string>
#include <vector>

#include "omnid_expert_yaml.hpp"
#include "omnid_plugin.hpp"
#include "omnid_schedule.hpp"

namespace {

using omnid::sdk::InvalidArgument;

class GaussianExpert final : public omnid::sdk::Expert {
 public:
  explicit GaussianExpert(const omnid_create_args& args) {
    const omnid::sdk::YamlReader r(args.config_path ? args.config_path : "");
    const YAML::Node cfg = r.load();
    r.allow(cfg, "",
            {"plugin", "modality", "state_dim", "action_dim", "horizon", "n_obs_steps",
             "n_action_steps", "dt", "mean", "std", "schedule", "family", "family_params",
             "cameras", "image_size", "depth"});
    modality_ = "state";
    r.opt(cfg, "modality", "", &modality_);
    state_dim_ = r.req<int>(cfg, "state_dim");
    const int action_dim = r.req<int>(cfg, "action_dim");
    const int horizon = r.req<int>(cfg, "horizon");
    const int n_obs = r.req<int>(cfg, "n_obs_steps");
    r.positive("action_dim", action_dim);
    r.positive("horizon", horizon);
    r.positive("n_obs_steps", n_obs);
    if (state_dim_ < 0) r.fail("state_dim", "must be >= 0");
    std_ = r.req<double>(cfg, "std");
    if (!(std_ > 0)) r.fail("std", "must be positive");
    read_mean(r, cfg, action_dim, horizon);
    const omnid_schedule s = omnid::sdk::read_schedule(r, cfg["schedule"]);
    alphas_cumprod_ = omnid::sdk::alphas_cumprod(s);
    declare_inputs(r, cfg);

    info_.modality = modality_.c_str();
    info_.action_dim = action_dim;
    info_.horizon = horizon;
    info_.n_obs_steps = n_obs;
    info_.n_action_steps = horizon;
    r.opt(cfg, "n_action_steps", "", &info_.n_action_steps);
    info_.dt = 0.1f;
    r.opt(cfg, "dt", "", &info_.dt);
    info_.cond_dim = 1;
    info_.schedule = s;
    info_.action_min = nullptr;
    info_.action_max = nullptr;
    info_.n_inputs = int32_t(specs_.size());
    info_.inputs = specs_.data();
    omnid_family family{};
    omnid::sdk::read_family(r, cfg, &family, &info_.noise);
    info_.family = family;
  }

  // mean: a scalar, one value per action dimension, or one per chunk element.
  void read_mean(const omnid::sdk::YamlReader& r, const YAML::Node& cfg, int action_dim,
                 int horizon) {
    const size_t n = size_t(horizon) * size_t(action_dim);
    if (!cfg["mean"]) r.fail("mean", "missing");
    if (cfg["mean"].IsScalar()) {
      mean_.assign(n, r.req<double>(cfg, "mean"));
      return;
    }
    const auto v = r.req<std::vector<double>>(cfg, "mean");
    if (v.size() == size_t(action_dim)) {
      for (int h = 0; h < horizon; ++h) mean_.insert(mean_.end(), v.begin(), v.end());
    } else if (v.size() == n) {
      mean_ = v;
    } else {
      r.fail("mean", "needs 1, action_dim (" + std::to_string(action_dim) +
                         ") or horizon*action_dim (" + std::to_string(n) + ") values, got " +
                         std::to_string(v.size()));
    }
  }

  // Optional camera inputs make the expert "need" a modality, so that tests and demos can
  // exercise dropping an expert whose views are missing. Their content is not used.
  void declare_inputs(const omnid::sdk::YamlReader& r, const YAML::Node& cfg) {
    std::vector<int> size{84, 84};
    bool depth = false;
    r.opt(cfg, "image_size", "", &size);
    r.opt(cfg, "depth", "", &depth);
    if (size.size() != 2) r.fail("image_size", "expected [height, width]");
    r.opt(cfg, "cameras", "", &cameras_);
    for (const std::string& cam : cameras_) {
      input_names_.push_back(cam + (depth ? ".depth" : ".rgb"));
      omnid_input_spec spec{};
      spec.kind = depth ? OMNID_INPUT_DEPTH : OMNID_INPUT_RGB;
      spec.height = size[0];
      spec.width = size[1];
      specs_.push_back(spec);
    }
    if (state_dim_ > 0) {
      input_names_.push_back("proprio");
      omnid_input_spec spec{};
      spec.kind = OMNID_INPUT_PROPRIO;
      spec.length = state_dim_;
      specs_.push_back(spec);
    }
    for (size_t i = 0; i < specs_.size(); ++i) {
      specs_[i].name = input_names_[i].c_str();
      if (i < cameras_.size()) specs_[i].camera = cameras_[i].c_str();
    }
  }

  const omnid_expert_info& info() const override { return info_; }

  // The Gaussian ignores the observation; its condition is the mean proprio value (or 0) so
  // that encode still reads and checks what it declared.
  void encode(const omnid_observation_batch& obs, float* out_cond) override {
    for (int64_t b = 0; b < obs.batch; ++b) out_cond[b] = 0.0f;
    if (state_dim_ == 0) return;
    const omnid_tensor& p = omnid::sdk::input(obs, "proprio");
    if (p.ndim != 3 || p.shape[0] != obs.batch || p.shape[2] != state_dim_)
      throw InvalidArgument("proprio: unexpected shape");
    const auto* v = static_cast<const float*>(p.data);
    const int64_t per_row = p.shape[1] * p.shape[2];
    for (int64_t b = 0; b < obs.batch; ++b) {
      double sum = 0;
      for (int64_t i = 0; i < per_row; ++i) sum += v[b * per_row + i];
      out_cond[b] = float(sum / double(per_row));
    }
  }

  void predict_level(int64_t batch, const float* x, const float* level, const float* /*cond*/,
                     float* out) override {
    const size_t n = mean_.size();
    const double s2 = std_ * std_, smin = info_.noise.sigma_min;
    for (int64_t b = 0; b < batch; ++b) {
      const double l = level[b];
      for (size_t i = 0; i < n; ++i) {
        const double xi = x[b * n + i], mu = mean_[i];
        double y;
        if (info_.family == OMNID_FAMILY_EDM) {
          y = mu + s2 * (xi - mu) / (s2 + l * l);
        } else if (info_.family == OMNID_FAMILY_CONSISTENCY) {
          y = mu + (xi - mu) * std::sqrt((s2 + smin * smin) / (s2 + l * l));
        } else if (info_.family == OMNID_FAMILY_FLOW) {
          const double var = (1 - l) * (1 - l) * s2 + l * l;
          y = (l - (1 - l) * s2) * (xi - (1 - l) * mu) / var - mu;
        } else {
          throw omnid::sdk::Unsupported(
              "predict_level: this gaussian expert is of the ddpm family");
        }
        out[b * n + i] = float(y);
      }
    }
  }

  void predict(int64_t batch, const float* x_t, const int64_t* t, const float* /*cond*/,
               float* out) override {
    if (info_.family != OMNID_FAMILY_DDPM)
      throw omnid::sdk::Unsupported("predict: this gaussian expert is not of the ddpm family");
    const size_t n = mean_.size();
    const double s2 = std_ * std_;
    for (int64_t b = 0; b < batch; ++b) {
      if (t[b] < 0 || t[b] >= int64_t(alphas_cumprod_.size()))
        throw InvalidArgument("timestep " + std::to_string(t[b]) + " outside the schedule");
      const double a = alphas_cumprod_[size_t(t[b])];
      const double sa = std::sqrt(a), s1a = std::sqrt(1.0 - a), denom = a * s2 + 1.0 - a;
      for (size_t i = 0; i < n; ++i) {
        const double x = x_t[b * n + i], r = (x - sa * mean_[i]) / denom;
        const double eps = s1a * r, x0 = mean_[i] + sa * s2 * r;
        double y = eps;
        if (info_.schedule.prediction_type == OMNID_PREDICT_SAMPLE) y = x0;
        if (info_.schedule.prediction_type == OMNID_PREDICT_V) y = sa * eps - s1a * x0;
        out[b * n + i] = float(y);
      }
    }
  }

  // Every output is affine in x per element (slope below), so the vector-Jacobian product is the
  // cotangent times that slope: exact, for the real-time chunking tests.
  void vjp(int64_t batch, const float* /*x*/, const float* level, const float* /*cond*/,
           const float* cotangent, float* out_grad) override {
    const size_t n = mean_.size();
    for (int64_t b = 0; b < batch; ++b) {
      const double slope = Slope(level[b]);
      for (size_t i = 0; i < n; ++i) out_grad[b * n + i] = float(slope * cotangent[b * n + i]);
    }
  }

 private:
  // d out / d x at a noise level (DDPM: the timestep).
  double Slope(double l) const {
    const double s2 = std_ * std_, smin = info_.noise.sigma_min;
    switch (info_.family) {
      case OMNID_FAMILY_EDM: return s2 / (s2 + l * l);
      case OMNID_FAMILY_CONSISTENCY: return std::sqrt((s2 + smin * smin) / (s2 + l * l));
      case OMNID_FAMILY_FLOW: return (l - (1 - l) * s2) / ((1 - l) * (1 - l) * s2 + l * l);
      default: break;
    }
    const int64_t t = int64_t(std::lround(l));
    if (t < 0 || t >= int64_t(alphas_cumprod_.size()))
      throw InvalidArgument("timestep " + std::to_string(t) + " outside the schedule");
    const double a = alphas_cumprod_[size_t(t)];
    const double sa = std::sqrt(a), s1a = std::sqrt(1.0 - a), denom = a * s2 + 1.0 - a;
    const double deps = s1a / denom, dx0 = sa * s2 / denom;
    if (info_.schedule.prediction_type == OMNID_PREDICT_SAMPLE) return dx0;
    if (info_.schedule.prediction_type == OMNID_PREDICT_V) return sa * deps - s1a * dx0;
    return deps;
  }

  std::string modality_;
  int state_dim_ = 0;
  double std_ = 1.0;
  std::vector<double> mean_;
  std::vector<double> alphas_cumprod_;
  std::vector<std::string> cameras_, input_names_;
  std::vector<omnid_input_spec> specs_;
  omnid_expert_info info_{};
};

}  // namespace

OMNID_EXPERT_PLUGIN(GaussianExpert, "gaussian", "1.0.0", 1)
