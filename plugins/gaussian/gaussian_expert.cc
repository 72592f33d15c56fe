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

#include "omnid_plugin.hpp"
#include "omnid_schedule.hpp"

namespace {

using omnid::sdk::InvalidArgument;

template <typename T>
T required(const YAML::Node& node, const std::string& key, const std::string& file) {
  if (!node[key]) throw std::runtime_error(file + ": missing key '" + key + "'");
  try {
    return node[key].as<T>();
  } catch (const YAML::Exception&) {
    throw std::runtime_error(file + ": key '" + key + "' has the wrong type");
  }
}

class GaussianExpert final : public omnid::sdk::Expert {
 public:
  explicit GaussianExpert(const omnid_create_args& args) {
    const std::string file = args.config_path ? args.config_path : "";
    YAML::Node cfg;
    try {
      cfg = YAML::LoadFile(file);
    } catch (const YAML::Exception& e) {
      throw std::runtime_error(file + ": " + e.what());
    }
    modality_ = cfg["modality"] ? cfg["modality"].as<std::string>() : "state";
    state_dim_ = required<int>(cfg, "state_dim", file);
    const int action_dim = required<int>(cfg, "action_dim", file);
    const int horizon = required<int>(cfg, "horizon", file);
    const int n_obs = required<int>(cfg, "n_obs_steps", file);
    if (action_dim <= 0 || horizon <= 0 || n_obs <= 0 || state_dim_ < 0)
      throw std::runtime_error(file + ": action_dim, horizon and n_obs_steps must be positive");
    std_ = required<double>(cfg, "std", file);
    if (!(std_ > 0)) throw std::runtime_error(file + ": key 'std' must be positive");

    // mean: a scalar, one value per action dimension, or one per chunk element.
    const size_t n = size_t(horizon) * action_dim;
    const YAML::Node mean = cfg["mean"];
    if (!mean) throw std::runtime_error(file + ": missing key 'mean'");
    if (mean.IsScalar()) {
      mean_.assign(n, mean.as<double>());
    } else {
      const auto v = mean.as<std::vector<double>>();
      if (v.size() == size_t(action_dim)) {
        for (int h = 0; h < horizon; ++h) mean_.insert(mean_.end(), v.begin(), v.end());
      } else if (v.size() == n) {
        mean_ = v;
      } else {
        throw std::runtime_error(file + ": key 'mean' needs 1, action_dim (" +
                                 std::to_string(action_dim) + ") or horizon*action_dim (" +
                                 std::to_string(n) + ") values, got " + std::to_string(v.size()));
      }
    }

    const YAML::Node sched = cfg["schedule"];
    omnid_schedule s{};
    s.num_train_timesteps =
        sched["num_train_timesteps"] ? sched["num_train_timesteps"].as<int>() : 100;
    const std::string beta =
        sched["beta_schedule"] ? sched["beta_schedule"].as<std::string>() : "squaredcos_cap_v2";
    s.beta_schedule = omnid::sdk::parse_beta_schedule(beta);
    if (s.beta_schedule == 0)
      throw std::runtime_error(file + ": unknown beta_schedule '" + beta + "'");
    s.beta_start = sched["beta_start"] ? sched["beta_start"].as<float>() : 1e-4f;
    s.beta_end = sched["beta_end"] ? sched["beta_end"].as<float>() : 2e-2f;
    const std::string pred =
        sched["prediction_type"] ? sched["prediction_type"].as<std::string>() : "epsilon";
    s.prediction_type = omnid::sdk::parse_prediction_type(pred);
    if (s.prediction_type < OMNID_PREDICT_EPSILON || s.prediction_type > OMNID_PREDICT_V)
      throw std::runtime_error(file + ": prediction_type '" + pred +
                               "' is not offered by gaussian");
    s.clip_sample = sched["clip_sample"] ? sched["clip_sample"].as<bool>() : true;
    s.clip_sample_range =
        sched["clip_sample_range"] ? sched["clip_sample_range"].as<float>() : 1.0f;
    alphas_cumprod_ = omnid::sdk::alphas_cumprod(s);

    // Optional camera inputs make the expert "need" a modality, so that tests and demos can
    // exercise dropping an expert whose views are missing. Their content is not used.
    if (cfg["cameras"]) {
      const int h = cfg["image_size"] ? cfg["image_size"][0].as<int>() : 84;
      const int w = cfg["image_size"] ? cfg["image_size"][1].as<int>() : 84;
      const bool depth = cfg["depth"] && cfg["depth"].as<bool>();
      for (const auto& cam : cfg["cameras"]) {
        cameras_.push_back(cam.as<std::string>());
        input_names_.push_back(cameras_.back() + (depth ? ".depth" : ".rgb"));
        specs_.push_back(omnid_input_spec{depth ? OMNID_INPUT_DEPTH : OMNID_INPUT_RGB,
                                          nullptr,
                                          nullptr,
                                          h,
                                          w,
                                          0,
                                          0,
                                          {0, 0, 0},
                                          {0, 0, 0}});
      }
    }
    if (state_dim_ > 0) {
      input_names_.push_back("proprio");
      specs_.push_back(omnid_input_spec{
          OMNID_INPUT_PROPRIO, nullptr, nullptr, 0, 0, state_dim_, 0, {0, 0, 0}, {0, 0, 0}});
    }
    for (size_t i = 0; i < specs_.size(); ++i) {
      specs_[i].name = input_names_[i].c_str();
      if (i < cameras_.size()) specs_[i].camera = cameras_[i].c_str();
    }

    info_.modality = modality_.c_str();
    info_.action_dim = action_dim;
    info_.horizon = horizon;
    info_.n_obs_steps = n_obs;
    info_.n_action_steps = cfg["n_action_steps"] ? cfg["n_action_steps"].as<int>() : horizon;
    info_.dt = cfg["dt"] ? cfg["dt"].as<float>() : 0.1f;
    info_.cond_dim = 1;
    info_.schedule = s;
    info_.action_min = nullptr;
    info_.action_max = nullptr;
    info_.n_inputs = int32_t(specs_.size());
    info_.inputs = specs_.data();
    read_family(cfg, file);
  }

  void read_family(const YAML::Node& cfg, const std::string& file) {
    const std::string family = cfg["family"] ? cfg["family"].as<std::string>() : "ddpm";
    if (family == "ddpm")
      info_.family = OMNID_FAMILY_DDPM;
    else if (family == "edm")
      info_.family = OMNID_FAMILY_EDM;
    else if (family == "consistency")
      info_.family = OMNID_FAMILY_CONSISTENCY;
    else if (family == "flow")
      info_.family = OMNID_FAMILY_FLOW;
    else
      throw std::runtime_error(file + ": key 'family': unknown '" + family + "'");
    const YAML::Node p = cfg["family_params"];
    auto get = [&](const char* key, float dflt) { return p && p[key] ? p[key].as<float>() : dflt; };
    info_.noise = {get("sigma_min", 0.02f), get("sigma_max", 80.0f), get("sigma_data", 0.5f),
                   get("rho", 7.0f)};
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
