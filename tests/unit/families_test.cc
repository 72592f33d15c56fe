// The few-step families through the real batcher on the Gaussian reference experts, whose model
// outputs are exact: convex composition of N(mu_a, s^2) and N(mu_b, s^2) is the model of
// N(w mu_a + (1 - w) mu_b, s^2) in every family, and every sampler is then an affine map of
// Gaussian noise, so the sampled law has a closed form per sampler and step count (computed here
// independently of the server) that the server's samples must match.
#include <gtest/gtest.h>

#include <cmath>
#include <future>
#include <numeric>

#include "engine/batcher.h"
#include "engine/sampler.h"
#include "policy_fixture.h"

namespace omnid {
namespace {

using test::LoadTestPolicy;
using test::MakeGeneration;
using test::MustLoad;
using test::SubmitProto;

constexpr double kS = 0.05, kSigmaMin = 0.002, kSigmaMax = 80.0;
const double kMu[2] = {0.5 * (-0.6 + 0.4), 0.5 * (0.2 - 0.4)};  // the composed mean per action dim

struct Law {
  double mean_factor;  // mean = mu * mean_factor (+ 0)
  double std;
};

// x_T = sigma_0 z; each Heun step multiplies x - mu by a factor.
Law EdmHeun(int steps) {
  std::vector<double> sig = KarrasSigmas(steps, kSigmaMin, kSigmaMax, 7.0);
  sig.push_back(0.0);
  double f = 1.0;
  const double s2 = kS * kS;
  for (int i = 0; i < steps; ++i) {
    const double s = sig[size_t(i)], sn = sig[size_t(i + 1)], h = sn - s;
    const double g1 = (1 - s2 / (s2 + s * s)) / s, ae = 1 + h * g1;
    double a = ae;
    if (sn > 0) a = 1 + h / 2 * (g1 + (1 - s2 / (s2 + sn * sn)) / sn * ae);
    f *= a;
  }
  return {1 - f, std::abs(f) * sig[0]};
}

// x = sigma_0 z, x0 = mu + c(sigma)(x - mu), then x = x0 + sqrt(sigma^2 - sigma_min^2) z ...
Law ConsistencyChain(const std::vector<double>& chain) {
  const double s2 = kS * kS, m2 = kSigmaMin * kSigmaMin;
  auto c = [&](double s) { return std::sqrt((s2 + m2) / (s2 + s * s)); };
  // Track x0 - mu = A * mu + noise with variance v (mean in units of mu).
  double a = -c(chain[0]), v = c(chain[0]) * c(chain[0]) * chain[0] * chain[0];
  for (size_t k = 1; k < chain.size(); ++k) {
    const double ck = c(chain[k]);
    a *= ck;
    v = ck * ck * (v + chain[k] * chain[k] - m2);
  }
  return {1 + a, std::sqrt(v)};
}

// x_1 = z; Euler or Heun on v(x, t) = alpha(t) (x - (1 - t) mu) - mu.
Law Flow(int steps, bool heun) {
  const double s2 = kS * kS;
  auto alpha = [&](double t) { return (t - (1 - t) * s2) / ((1 - t) * (1 - t) * s2 + t * t); };
  double am = 0, bm = 0, var = 1;  // x = am * z-mean(0) + bm * mu; var of x
  for (int i = 0; i < steps; ++i) {
    const double t = 1 - double(i) / steps, tn = 1 - double(i + 1) / steps, h = tn - t;
    const double a1 = alpha(t);
    // v1 = a1 x - (a1 (1 - t) + 1) mu
    const double k1x = a1, k1m = -(a1 * (1 - t) + 1);
    double kx = 1 + h * k1x, km = h * k1m;
    if (heun) {
      const double a2 = alpha(tn);
      // x_e = (1 + h a1) x + h k1m mu; v2 = a2 x_e - (a2 (1 - tn) + 1) mu
      const double exx = 1 + h * k1x, exm = h * k1m;
      const double k2x = a2 * exx, k2m = a2 * exm - (a2 * (1 - tn) + 1);
      kx = 1 + h / 2 * (k1x + k2x);
      km = h / 2 * (k1m + k2m);
    }
    bm = kx * bm + km;
    am = kx * am;
    var *= kx * kx;
  }
  (void)am;
  return {bm, std::sqrt(var)};
}

class Families : public ::testing::Test {
 protected:
  void SetUp() override {
    BatchingConfig b;
    b.max_batch = 64;
    batcher_ = std::make_unique<Batcher>(b, LimitsConfig(), ThreadsConfig(), &metrics_);
    std::map<std::string, std::shared_ptr<Policy>> p;
    for (const char* name : {"gab", "gab_edm", "gab_cm", "gab_flow", "gab_edm_cm", "gab_eps_v"})
      p[name] = MustLoad(std::string("policies/") + name + ".yaml");
    batcher_->SetGeneration(MakeGeneration(p));
  }

  static v1::PredictRequest Request(const std::string& policy, uint64_t seed) {
    v1::PredictRequest r;
    r.set_policy(policy);
    for (int i = 0; i < 2; ++i) {
      auto* o = r.add_observations();
      for (int k = 0; k < 4; ++k) o->add_proprio(0.0f);
    }
    r.set_seed(seed);
    return r;
  }

  std::vector<std::pair<Status, v1::PredictResponse>> Run(
      const std::vector<v1::PredictRequest>& reqs) {
    std::vector<v1::PredictResponse> resp(reqs.size());
    std::vector<std::promise<Status>> done(reqs.size());
    for (size_t i = 0; i < reqs.size(); ++i)
      SubmitProto(*batcher_, reqs[i], &resp[i], Clock::time_point::max(), nullptr,
                  [&done, i](const Status& s) { done[i].set_value(s); });
    std::vector<std::pair<Status, v1::PredictResponse>> out;
    for (size_t i = 0; i < reqs.size(); ++i) out.emplace_back(done[i].get_future().get(), resp[i]);
    return out;
  }

  // Samples 256 chunks and checks each action dimension's mean and spread against the law.
  void ExpectLaw(const std::string& policy, const Law& law, const v1::Sampler* sampler = nullptr) {
    std::vector<v1::PredictRequest> reqs;
    for (uint64_t s = 0; s < 256; ++s) {
      reqs.push_back(Request(policy, 1000 + s));
      if (sampler) *reqs.back().mutable_sampler() = *sampler;
    }
    std::vector<double> sum(2, 0), sq(2, 0);
    size_t n = 0;
    for (const auto& [st, r] : Run(reqs)) {
      ASSERT_TRUE(st.ok()) << st.message();
      for (int i = 0; i < r.actions_size(); ++i) {
        sum[size_t(i % 2)] += r.actions(i);
        sq[size_t(i % 2)] += double(r.actions(i)) * r.actions(i);
      }
      n += size_t(r.actions_size() / 2);
    }
    for (size_t d = 0; d < 2; ++d) {
      const double mean = sum[d] / double(n), sd = std::sqrt(sq[d] / double(n) - mean * mean);
      EXPECT_NEAR(mean, kMu[d] * law.mean_factor, 0.004 + 4 * law.std / std::sqrt(double(n)))
          << policy << " dim " << d;
      EXPECT_NEAR(sd, law.std, 0.1 * law.std + 0.002) << policy << " dim " << d;
    }
  }

  Metrics metrics_;
  std::unique_ptr<Batcher> batcher_;
};

TEST_F(Families, EdmHeunSamplesTheComposedGaussian) {
  const Law law = EdmHeun(18);
  EXPECT_NEAR(law.mean_factor, 1.0, 0.02);  // the ODE lands on N(mu, s^2)
  EXPECT_NEAR(law.std, kS, 0.15 * kS);      // 18 Heun steps: within 15 % of the exact spread
  ExpectLaw("gab_edm", law);
}

TEST_F(Families, ConsistencyOneAndThreeStepsFollowTheirClosedForm) {
  ExpectLaw("gab_cm", ConsistencyChain({kSigmaMax}));
  v1::Sampler s;
  s.set_kind("consistency");
  for (float v : {80.0f, 1.0f, 0.1f}) s.add_sigmas(v);
  ExpectLaw("gab_cm", ConsistencyChain({80.0, 1.0, 0.1}), &s);
}

TEST_F(Families, FlowEulerAndHeunFollowTheirClosedForm) {
  ExpectLaw("gab_flow", Flow(10, false));
  v1::Sampler s;
  s.set_kind("flow");
  s.set_steps(3);
  s.set_method("heun");
  ExpectLaw("gab_flow", Flow(3, true), &s);
}

TEST_F(Families, EdmAndConsistencyExpertsComposeInTheDenoisedEstimate) {
  // ga as an EDM denoiser, gb as a consistency function: at sigma both are affine in x with the
  // same mean, so the composed chain has the composed mean; the spread lies between the two.
  const std::vector<double> chain =
      DefaultConsistencyChain(2, omnid_noise_levels{0.002f, 80.0f, 0.5f, 7.0f});
  const Law cm = ConsistencyChain(chain);
  std::vector<v1::PredictRequest> reqs;
  for (uint64_t s = 0; s < 128; ++s) reqs.push_back(Request("gab_edm_cm", s));
  double sum0 = 0;
  size_t n = 0;
  for (const auto& [st, r] : Run(reqs)) {
    ASSERT_TRUE(st.ok()) << st.message();
    for (int i = 0; i < r.actions_size(); i += 2, ++n) sum0 += r.actions(i);
  }
  EXPECT_NEAR(sum0 / double(n), kMu[0] * cm.mean_factor, 0.01);
}

TEST_F(Families, AVPredictionExpertComposesWithAnEpsilonExpertExactly) {
  // gb_v is gb with v_prediction: converted to epsilon at the same alpha-bar before composing,
  // the composition is the same as of the two epsilon experts, to rounding.
  std::vector<v1::PredictRequest> reqs = {Request("gab", 7), Request("gab_eps_v", 7)};
  const auto out = Run(reqs);
  ASSERT_TRUE(out[0].first.ok() && out[1].first.ok()) << out[1].first.message();
  for (int i = 0; i < out[0].second.actions_size(); ++i)
    EXPECT_NEAR(out[0].second.actions(i), out[1].second.actions(i), 1e-5);
}

TEST_F(Families, ASamplerTheFamilyDoesNotRunIsRefusedNamingTheField) {
  v1::PredictRequest r = Request("gab_flow", 1);
  r.mutable_sampler()->set_kind("ddim");
  auto out = Run({r});
  EXPECT_EQ(out[0].first.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(out[0].first.message().find("sampler.kind: \"ddim\" does not sample flow experts"),
            std::string::npos)
      << out[0].first.message();
  r = Request("gab_cm", 1);
  r.mutable_sampler()->set_kind("consistency");
  for (float v : {80.0f, 2.0f, 5.0f}) r.mutable_sampler()->add_sigmas(v);
  out = Run({r});
  EXPECT_EQ(out[0].first.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(out[0].first.message().find("sampler.sigmas: the chain must decrease"),
            std::string::npos)
      << out[0].first.message();
  r = Request("gab_cm", 1);
  r.mutable_sampler()->add_sigmas(500.0f);
  out = Run({r});
  EXPECT_NE(out[0].first.message().find("sampler.sigmas[0]: 500"), std::string::npos)
      << out[0].first.message();
  r = Request("gab_edm", 1);
  r.mutable_sampler()->set_steps(5000);
  out = Run({r});
  EXPECT_NE(out[0].first.message().find("sampler.steps: 5000 exceeds limits.max_sampler_steps"),
            std::string::npos)
      << out[0].first.message();
  r = Request("gab_edm", 1);
  r.mutable_sampler()->set_eta(0.5f);
  out = Run({r});
  EXPECT_NE(out[0].first.message().find("sampler.eta: only the ddim sampler takes eta"),
            std::string::npos)
      << out[0].first.message();
}

TEST(FamilyLoad, ExpertsOfFamiliesThatDoNotComposeAreRefusedNamingBoth) {
  std::shared_ptr<Policy> p;
  const Status s = LoadTestPolicy("bad/family_mismatch.yaml", &p);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("experts 'ga' (ddpm) and 'gf' (flow) cannot be composed exactly"),
            std::string::npos)
      << s.message();
}

}  // namespace
}  // namespace omnid
