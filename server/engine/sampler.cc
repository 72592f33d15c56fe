#include "engine/sampler.h"

#include <algorithm>
#include <cmath>

#include "plugin/expert.h"

namespace omnid {
namespace {

float Clip(const FamilySchedule& f, float v) {
  return f.clip ? std::clamp(v, -f.clip_range, f.clip_range) : v;
}

// x = w (a y + b z) + (1 - w) x per element, z ~ N(0, 1) (drawn for every element).
void BlendNoised(const float* y, const float* w, double a, double b, Rng& rng,
                 std::vector<float>* x) {
  for (size_t k = 0; k < x->size(); ++k) {
    const double z = rng.Normal();
    (*x)[k] = float(w[k] * (a * y[k] + b * z) + (1.0 - w[k]) * (*x)[k]);
  }
}

class DdpmSampler final : public Sampler {
 public:
  explicit DdpmSampler(std::unique_ptr<Scheduler> s) : s_(std::move(s)) {
    num_evals_ = s_->num_steps();
  }
  void Start(size_t n, Rng& rng) override {
    x_.resize(n);
    rng.FillNormal(x_.data(), n);  // x_T ~ N(0, I)
    eval_x_ = x_;
  }
  bool integer_timesteps() const override { return true; }
  int64_t timestep() const override {
    return s_->timesteps()[size_t(std::min(done_, num_evals_ - 1))];
  }
  void Advance(const float* composed, Rng& rng) override {
    s_->Step(done_, composed, x_.data(), x_.size(), rng);
    eval_x_ = x_;
    ++done_;
  }
  Scale scale() const override {
    const double ab = s_->alphas_cumprod()[size_t(timestep())];
    return {std::sqrt(ab), std::sqrt(1.0 - ab)};
  }
  void Inpaint(const float* y, const float* w, Rng& rng) override {
    const Scale sc = scale();
    BlendNoised(y, w, sc.a, sc.b, rng, &x_);
    eval_x_ = x_;
  }

 private:
  std::unique_ptr<Scheduler> s_;
};

// Karras et al.'s Algorithm 1 (deterministic): Heun between levels, Euler onto sigma = 0.
class EdmSampler final : public Sampler {
 public:
  EdmSampler(const FamilySchedule& f, std::vector<double> sigmas, bool heun)
      : f_(f), sig_(std::move(sigmas)), heun_(heun) {
    output_ = Output::kDenoised;
    sig_.push_back(0.0);
    const int n = int(sig_.size()) - 1;
    num_evals_ = heun ? 2 * n - 1 : n;
  }
  void Start(size_t n, Rng& rng) override {
    x_.resize(n);
    rng.FillNormal(x_.data(), n);
    for (float& v : x_) v = float(v * sig_[0]);
    eval_x_ = x_;
    d_.assign(n, 0.0f);
  }
  float level() const override { return float(second_ ? sig_[i_ + 1] : sig_[i_]); }
  Scale scale() const override { return {1.0, level()}; }
  void Inpaint(const float* y, const float* w, Rng& rng) override {
    if (second_) return;
    BlendNoised(y, w, 1.0, sig_[i_], rng, &x_);
    eval_x_ = x_;
  }
  void Advance(const float* denoised, Rng&) override {
    const size_t n = x_.size();
    const double s = sig_[i_], s_next = sig_[i_ + 1], h = s_next - s;
    if (!second_) {
      for (size_t k = 0; k < n; ++k) d_[k] = float((x_[k] - Clip(f_, denoised[k])) / s);
      if (heun_ && s_next > 0) {
        for (size_t k = 0; k < n; ++k) eval_x_[k] = float(x_[k] + h * d_[k]);
        second_ = true;
      } else {
        for (size_t k = 0; k < n; ++k) x_[k] = float(x_[k] + h * d_[k]);
        ++i_;
        eval_x_ = x_;
      }
    } else {
      for (size_t k = 0; k < n; ++k) {
        const double d2 = (eval_x_[k] - Clip(f_, denoised[k])) / s_next;
        x_[k] = float(x_[k] + h * 0.5 * (d_[k] + d2));
      }
      second_ = false;
      ++i_;
      eval_x_ = x_;
    }
    ++done_;
  }

 private:
  FamilySchedule f_;
  std::vector<double> sig_;  // the levels, then 0
  bool heun_;
  size_t i_ = 0;
  bool second_ = false;  // evaluating Heun's corrector at sig_[i_ + 1]
  std::vector<float> d_;
};

class ConsistencySampler final : public Sampler {
 public:
  ConsistencySampler(const FamilySchedule& f, std::vector<double> chain)
      : f_(f), chain_(std::move(chain)) {
    output_ = Output::kDenoised;
    num_evals_ = int(chain_.size());
  }
  Scale scale() const override { return {1.0, level()}; }
  void Inpaint(const float* y, const float* w, Rng& rng) override {
    BlendNoised(y, w, 1.0, level(), rng, &eval_x_);
  }
  void Start(size_t n, Rng& rng) override {
    eval_x_.resize(n);
    rng.FillNormal(eval_x_.data(), n);
    for (float& v : eval_x_) v = float(v * chain_[0]);
    x_.assign(n, 0.0f);
  }
  float level() const override { return float(chain_[size_t(std::min(done_, num_evals_ - 1))]); }
  void Advance(const float* f, Rng& rng) override {
    const size_t n = x_.size();
    for (size_t k = 0; k < n; ++k) x_[k] = Clip(f_, f[k]);  // the x0 estimate
    ++done_;
    if (done_ < num_evals_) {
      const double s = chain_[size_t(done_)], m = f_.noise.sigma_min;
      const double scale = std::sqrt(std::max(s * s - m * m, 0.0));
      for (size_t k = 0; k < n; ++k) eval_x_[k] = float(x_[k] + scale * rng.Normal());
    }
  }

 private:
  FamilySchedule f_;
  std::vector<double> chain_;
};

// Rectified flow, t from 1 to 0 in `steps` uniform steps.
class FlowSampler final : public Sampler {
 public:
  FlowSampler(int steps, bool heun) : steps_(steps), heun_(heun) {
    output_ = Output::kVelocity;
    num_evals_ = heun ? 2 * steps : steps;
  }
  Scale scale() const override { return {1.0 - level(), level()}; }
  void Inpaint(const float* y, const float* w, Rng& rng) override {
    if (second_) return;
    BlendNoised(y, w, 1.0 - T(i_), T(i_), rng, &x_);
    eval_x_ = x_;
  }
  void Start(size_t n, Rng& rng) override {
    x_.resize(n);
    rng.FillNormal(x_.data(), n);
    eval_x_ = x_;
    v_.assign(n, 0.0f);
  }
  float level() const override { return float(T(second_ ? i_ + 1 : i_)); }
  void Advance(const float* v, Rng&) override {
    const size_t n = x_.size();
    const double h = T(i_ + 1) - T(i_);
    if (!second_) {
      if (heun_) {
        for (size_t k = 0; k < n; ++k) {
          v_[k] = v[k];
          eval_x_[k] = float(x_[k] + h * v[k]);
        }
        second_ = true;
      } else {
        for (size_t k = 0; k < n; ++k) x_[k] = float(x_[k] + h * v[k]);
        ++i_;
        eval_x_ = x_;
      }
    } else {
      for (size_t k = 0; k < n; ++k) x_[k] = float(x_[k] + h * 0.5 * (double(v_[k]) + v[k]));
      second_ = false;
      ++i_;
      eval_x_ = x_;
    }
    ++done_;
  }

 private:
  double T(int i) const { return 1.0 - double(i) / double(steps_); }
  int steps_;
  bool heun_;
  int i_ = 0;
  bool second_ = false;
  std::vector<float> v_;
};

Status CheckChain(const std::vector<double>& chain, const omnid_noise_levels& noise,
                  const std::string& field) {
  for (size_t i = 0; i < chain.size(); ++i) {
    const double s = chain[i];
    if (!std::isfinite(s) || s < noise.sigma_min || s > noise.sigma_max * (1 + 1e-6))
      return InvalidArgument(field + ".sigmas[" + std::to_string(i) + "]: " + std::to_string(s) +
                             " is outside the experts' noise levels [" +
                             std::to_string(noise.sigma_min) + ", " +
                             std::to_string(noise.sigma_max) + "]");
    if (i > 0 && !(s < chain[i - 1]))
      return InvalidArgument(field + ".sigmas: the chain must decrease, but sigmas[" +
                             std::to_string(i) + "] = " + std::to_string(s) + " follows " +
                             std::to_string(chain[i - 1]));
  }
  return Status::Ok();
}

}  // namespace

void Sampler::ToDenoised(const float* c, float* x0) const {
  const Scale sc = scale();
  const std::vector<float>& x = eval_x_;
  for (size_t k = 0; k < x.size(); ++k) {
    switch (output_) {
      case Output::kEpsilon: x0[k] = float((x[k] - sc.b * c[k]) / sc.a); break;
      case Output::kDenoised: x0[k] = c[k]; break;
      case Output::kVelocity: x0[k] = float(x[k] - sc.b * c[k]); break;
    }
  }
}

void Sampler::FromDenoised(const float* x0, float* c) const {
  const Scale sc = scale();
  const std::vector<float>& x = eval_x_;
  for (size_t k = 0; k < x.size(); ++k) {
    switch (output_) {
      case Output::kEpsilon: c[k] = float((x[k] - sc.a * x0[k]) / sc.b); break;
      case Output::kDenoised: c[k] = x0[k]; break;
      case Output::kVelocity: c[k] = float((x[k] - x0[k]) / sc.b); break;
    }
  }
}

void Sampler::DenoisedVjp(const float* e, float* g) const {
  const Scale sc = scale();
  for (size_t k = 0; k < eval_x_.size(); ++k) {
    switch (output_) {
      case Output::kEpsilon:
        g[k] = float((e[k] - sc.b * g[k]) / sc.a);
        break;  // x0 = (x - b eps) / a
      case Output::kDenoised: break;
      case Output::kVelocity: g[k] = float(e[k] - sc.b * g[k]); break;  // x0 = x - t v
    }
  }
}

bool ParseSamplerKind(const std::string& s, SamplerKind* out) {
  if (s == "ddpm")
    *out = SamplerKind::kDdpm;
  else if (s == "ddim")
    *out = SamplerKind::kDdim;
  else if (s == "edm")
    *out = SamplerKind::kEdm;
  else if (s == "consistency")
    *out = SamplerKind::kConsistency;
  else if (s == "flow")
    *out = SamplerKind::kFlow;
  else
    return false;
  return true;
}

const char* SamplerKindName(SamplerKind k) {
  switch (k) {
    case SamplerKind::kDdpm: return "ddpm";
    case SamplerKind::kDdim: return "ddim";
    case SamplerKind::kEdm: return "edm";
    case SamplerKind::kConsistency: return "consistency";
    case SamplerKind::kFlow: return "flow";
  }
  return "ddim";
}

std::string SupportedKinds(omnid_family f) {
  switch (f) {
    case OMNID_FAMILY_DDPM: return "\"ddpm\" or \"ddim\"";
    case OMNID_FAMILY_EDM: return "\"edm\" or \"consistency\"";
    case OMNID_FAMILY_CONSISTENCY: return "\"consistency\"";
    case OMNID_FAMILY_FLOW: return "\"flow\"";
  }
  return "";
}

std::vector<double> KarrasSigmas(int n, double sigma_min, double sigma_max, double rho) {
  if (n <= 1) return {sigma_max};
  std::vector<double> out(static_cast<size_t>(n));
  const double lo = std::pow(sigma_min, 1.0 / rho), hi = std::pow(sigma_max, 1.0 / rho);
  for (int i = 0; i < n; ++i)
    out[size_t(i)] = std::pow(hi + double(i) / double(n - 1) * (lo - hi), rho);
  return out;
}

std::vector<double> DefaultConsistencyChain(int steps, const omnid_noise_levels& noise) {
  std::vector<double> k = KarrasSigmas(steps + 1, noise.sigma_min, noise.sigma_max, noise.rho);
  k.resize(size_t(steps));
  return k;
}

Status Sampler::Create(const FamilySchedule& family, const SamplerSpec& spec, int max_steps,
                       const std::string& field, std::unique_ptr<Sampler>* out) {
  const std::string kinds = SupportedKinds(family.family);
  const std::string name = SamplerKindName(spec.kind);
  if (kinds.find("\"" + name + "\"") == std::string::npos)
    return InvalidArgument(field + ".kind: \"" + name + "\" does not sample " +
                           FamilyName(family.family) + " experts (expected " + kinds + ")");
  const int steps = spec.steps;
  if (steps > max_steps)
    return InvalidArgument(field + ".steps: " + std::to_string(steps) +
                           " exceeds limits.max_sampler_steps (" + std::to_string(max_steps) + ")");
  if (steps < 1)
    return InvalidArgument(field + ".steps: expected at least 1, got " + std::to_string(steps));
  switch (spec.kind) {
    case SamplerKind::kDdpm:
    case SamplerKind::kDdim: {
      std::unique_ptr<Scheduler> s;
      if (Status st = Scheduler::Create(family.ddpm, spec.kind, steps, spec.eta, &s); !st.ok()) {
        const std::string& m = st.message();
        return InvalidArgument(m.rfind("sampler.", 0) == 0 ? field + m.substr(7)
                                                           : field + ": " + m);
      }
      *out = std::make_unique<DdpmSampler>(std::move(s));
      return Status::Ok();
    }
    case SamplerKind::kEdm:
      *out = std::make_unique<EdmSampler>(
          family,
          KarrasSigmas(steps, family.noise.sigma_min, family.noise.sigma_max, family.noise.rho),
          spec.heun);
      return Status::Ok();
    case SamplerKind::kConsistency: {
      std::vector<double> chain =
          spec.sigmas.empty() ? DefaultConsistencyChain(steps, family.noise) : spec.sigmas;
      if (!spec.sigmas.empty() && int(spec.sigmas.size()) != steps)
        return InvalidArgument(field + ".sigmas: " + std::to_string(spec.sigmas.size()) +
                               " levels for " + std::to_string(steps) + " steps");
      if (Status st = CheckChain(chain, family.noise, field); !st.ok()) return st;
      *out = std::make_unique<ConsistencySampler>(family, std::move(chain));
      return Status::Ok();
    }
    case SamplerKind::kFlow:
      *out = std::make_unique<FlowSampler>(steps, spec.heun);
      return Status::Ok();
  }
  return InvalidArgument(field + ".kind: unknown");
}

}  // namespace omnid
