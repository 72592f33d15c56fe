// Sampler: one request's sampling loop, for every model family (omnid_plugin.h, "family").
//
//   ddpm, ddim   DDPM-family experts at integer train timesteps (Scheduler, diffusers semantics).
//   edm          the probability-flow ODE of EDM / consistency experts over Karras noise levels,
//                Heun (default; Euler on the last step) or Euler (Karras et al. 2022, Alg. 1).
//   consistency  multistep consistency sampling (Song et al. 2023): x = sigma_0 z, x0 = f(x,
//                sigma_0), then for each later level x = x0 + sqrt(sigma^2 - sigma_min^2) z,
//                x0 = f(x, sigma). 1..N steps; the chain of levels is configurable.
//   flow         rectified flow from t = 1 (noise) to 0 in N uniform steps, Euler or Heun.
//
// The engine asks a Sampler what to evaluate next (input(), timestep() / level()), evaluates every
// expert there, composes their outputs and hands the result to Advance(). The composed quantity
// is the family's: epsilon (ddpm, after converting other prediction types), the denoised
// estimate D(x, sigma) (edm, consistency) or the velocity (flow). All randomness comes from the
// request's Rng, so a result never depends on the batch.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "engine/rng.h"
#include "engine/scheduler.h"
#include "omnid_plugin.h"

namespace omnid {

// What a policy's experts share and the samplers need.
struct FamilySchedule {
  omnid_family family = OMNID_FAMILY_DDPM;
  omnid_schedule ddpm{};       // ddpm: the training schedule (prediction_type: what is composed)
  omnid_noise_levels noise{};  // edm, consistency
  bool clip = false;           // clip the composed x0 / D estimate to [-clip_range, clip_range]
  float clip_range = 1.0f;
};

struct SamplerSpec {
  SamplerKind kind = SamplerKind::kDdim;
  int steps = 10;
  float eta = 0.0f;
  std::vector<double> sigmas;  // consistency: the chain (empty: the default for `steps`)
  bool heun = true;            // edm, flow: Heun (true) or Euler
};

bool ParseSamplerKind(const std::string& s, SamplerKind* out);
const char* SamplerKindName(SamplerKind k);
// Sampler kinds a family runs, e.g. "ddpm, ddim".
std::string SupportedKinds(omnid_family f);

// The levels sigma_max .. sigma_min with `n` points spaced as Karras et al. eq. 5.
std::vector<double> KarrasSigmas(int n, double sigma_min, double sigma_max, double rho);
// The consistency sampler's default chain for `steps` steps: the first `steps` of the Karras
// levels with steps + 1 points (sigma_max alone for one step).
std::vector<double> DefaultConsistencyChain(int steps, const omnid_noise_levels& noise);

class Sampler {
 public:
  // Validates the spec against the family (INVALID_ARGUMENT naming the sampler's field, prefixed
  // by `field`, e.g. "sampler") and builds the sampler. max_steps bounds the step count.
  static Status Create(const FamilySchedule& family, const SamplerSpec& spec, int max_steps,
                       const std::string& field, std::unique_ptr<Sampler>* out);
  virtual ~Sampler() = default;

  // Draws the starting sample (n values) from rng.
  virtual void Start(size_t n, Rng& rng) = 0;
  int num_evals() const { return num_evals_; }
  int evals_done() const { return done_; }
  bool done() const { return done_ >= num_evals_; }
  // Where the model is evaluated next: input() at timestep() (ddpm) or level() (others).
  const std::vector<float>& input() const { return eval_x_; }
  virtual bool integer_timesteps() const { return false; }
  virtual int64_t timestep() const { return 0; }
  virtual float level() const { return 0.0f; }
  // Consumes the composed model output at the current evaluation (n values).
  virtual void Advance(const float* composed, Rng& rng) = 0;
  // The sampled chunk in normalized action space, once done().
  const std::vector<float>& result() const { return x_; }
  std::vector<float>& mutable_result() { return x_; }

  // Real-time chunking (engine/real_time.h). The next evaluation's input as x = a x0 + b n.
  struct Scale {
    double a = 1, b = 0;
  };
  virtual Scale scale() const = 0;
  // The composed output is the family's (epsilon, the denoised estimate, or the velocity); these
  // turn it into the denoised estimate x0 at input() and back.
  void ToDenoised(const float* composed, float* x0) const;
  void FromDenoised(const float* x0, float* composed) const;
  // d x0 / d x from the composed output's vector-Jacobian product g at input() (in place).
  void DenoisedVjp(const float* cotangent, float* g) const;
  // Gradient-free inpainting: `target` noised to the next evaluation's level replaces its input
  // element by element with `weight` (none on Heun's corrector evaluations). Draws n normals.
  virtual void Inpaint(const float* target, const float* weight, Rng& rng) = 0;

 protected:
  enum class Output { kEpsilon, kDenoised, kVelocity };
  Output output_ = Output::kEpsilon;
  int num_evals_ = 0, done_ = 0;
  std::vector<float> x_;       // the state
  std::vector<float> eval_x_;  // where the model is evaluated next
};

}  // namespace omnid
