// Scheduler values against an independent computation: alphas_cumprod below were computed in
// float64 with numpy from diffusers' formulas (betas_for_alpha_bar with the cosine alpha_bar,
// max_beta 0.999; linear = linspace(1e-4, 0.02, 100)), then each step's expected value is
// computed here from the DDIM / DDPM equations written out directly.
#include "engine/scheduler.h"

#include <gtest/gtest.h>

#include <cmath>

#include "omnid_schedule.hpp"

namespace omnid {
namespace {

constexpr double kCos0 = 0.9993687184016583, kCos10 = 0.9667167048805273,
                 kCos50 = 0.4782646329454781, kCos90 = 0.019544376399434123,
                 kCos99 = 2.4285722793500615e-07;

omnid_schedule Cosine(int32_t prediction = OMNID_PREDICT_EPSILON, bool clip = true) {
  return omnid_schedule{100, OMNID_BETA_SQUAREDCOS_CAP_V2, 1e-4f, 2e-2f, prediction, clip, 1.0f};
}

std::unique_ptr<Scheduler> Make(const omnid_schedule& s, SamplerKind k, int steps, float eta = 0) {
  std::unique_ptr<Scheduler> out;
  Status st = Scheduler::Create(s, k, steps, eta, &out);
  EXPECT_TRUE(st.ok()) << st.message();
  return out;
}

TEST(NoiseSchedule, SquaredCosCapV2MatchesReference) {
  const auto a = sdk::alphas_cumprod(Cosine());
  ASSERT_EQ(a.size(), 100u);
  EXPECT_NEAR(a[0], kCos0, 1e-12);
  EXPECT_NEAR(a[10], kCos10, 1e-12);
  EXPECT_NEAR(a[50], kCos50, 1e-12);
  EXPECT_NEAR(a[90], kCos90, 1e-12);
  EXPECT_NEAR(a[99], kCos99, 1e-15);
}

TEST(NoiseSchedule, LinearMatchesReference) {
  omnid_schedule s = Cosine();
  s.beta_schedule = OMNID_BETA_LINEAR;
  const auto a = sdk::alphas_cumprod(s);
  EXPECT_NEAR(a[0], 0.9999, 1e-7);
  EXPECT_NEAR(a[50], 0.7692913123069753, 1e-6);
  EXPECT_NEAR(a[99], 0.3635632480554922, 1e-6);
}

TEST(Scheduler, DdimUsesLeadingSpacing) {
  EXPECT_EQ(Make(Cosine(), SamplerKind::kDdim, 10)->timesteps(),
            (std::vector<int64_t>{90, 80, 70, 60, 50, 40, 30, 20, 10, 0}));
  EXPECT_EQ(Make(Cosine(), SamplerKind::kDdim, 16)->timesteps().front(), 90);  // 15 * (100 / 16)
  EXPECT_EQ(Make(Cosine(), SamplerKind::kDdim, 16)->timesteps()[1], 84);
  const auto ddpm = Make(Cosine(), SamplerKind::kDdpm, 100)->timesteps();
  EXPECT_EQ(ddpm.front(), 99);
  EXPECT_EQ(ddpm.back(), 0);
  EXPECT_EQ(ddpm.size(), 100u);
}

TEST(Scheduler, RefusesStepsOutsideTheSchedule) {
  std::unique_ptr<Scheduler> s;
  Status st = Scheduler::Create(Cosine(), SamplerKind::kDdim, 101, 0, &s);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("sampler.steps: expected 1..100"), std::string::npos) << st.message();
  EXPECT_FALSE(Scheduler::Create(Cosine(), SamplerKind::kDdim, 0, 0, &s).ok());
}

TEST(Scheduler, DdimEpsilonStepUnclipped) {
  auto s = Make(Cosine(), SamplerKind::kDdim, 10);
  // Step index 8 is t = 10 -> prev 0.
  float x = 0.3f;
  const float eps = 0.1f;
  Rng rng(1);
  s->Step(8, &eps, &x, 1, rng);
  const double x0 = (0.3 - std::sqrt(1 - kCos10) * 0.1) / std::sqrt(kCos10);
  ASSERT_LT(std::abs(x0), 1.0);
  EXPECT_NEAR(x, std::sqrt(kCos0) * x0 + std::sqrt(1 - kCos0) * 0.1, 1e-6);
}

TEST(Scheduler, DdimClipsThePredictedSample) {
  auto s = Make(Cosine(), SamplerKind::kDdim, 10);
  float x = 0.9f;
  const float eps = -0.2f;
  Rng rng(1);
  s->Step(0, &eps, &x, 1, rng);  // t = 90 -> 80; x0 = 7.85 clips to 1
  EXPECT_NEAR(x, 0.10050224813843517, 1e-6);
}

TEST(Scheduler, DdimFinalStepLandsOnAlphaOne) {
  auto s = Make(Cosine(), SamplerKind::kDdim, 10);
  float x = 0.3f;
  const float eps = 0.1f;
  Rng rng(1);
  s->Step(9, &eps, &x, 1, rng);  // t = 0, set_alpha_to_one: the result is x0 itself
  EXPECT_NEAR(x, 0.2975814118756863, 1e-6);
}

TEST(Scheduler, DdimVPrediction) {
  auto s = Make(Cosine(OMNID_PREDICT_V, false), SamplerKind::kDdim, 10);
  float x = 0.3f;
  const float v = 0.05f;
  Rng rng(1);
  s->Step(0, &v, &x, 1, rng);
  EXPECT_NEAR(x, 0.28860340480327973, 1e-6);
}

TEST(Scheduler, DdimSamplePredictionReturnsTheSampleAtTheEnd) {
  auto s = Make(Cosine(OMNID_PREDICT_SAMPLE), SamplerKind::kDdim, 10);
  float x = 0.8f;
  const float x0 = -0.25f;
  Rng rng(1);
  s->Step(9, &x0, &x, 1, rng);
  EXPECT_NEAR(x, -0.25, 1e-6);
}

TEST(Scheduler, DdpmPosteriorMeanPlusFixedSmallNoise) {
  auto s = Make(Cosine(), SamplerKind::kDdpm, 100);
  float x = 0.3f;
  const float eps = 0.1f;
  Rng rng(7), same(7);
  s->Step(49, &eps, &x, 1, rng);  // t = 50 -> 49
  const double expected = 0.3004089640203256 + 0.1749410452965152 * same.Normal();
  EXPECT_NEAR(x, expected, 1e-5);
}

TEST(Scheduler, DdpmFinalStepAddsNoNoise) {
  auto s = Make(Cosine(), SamplerKind::kDdpm, 100);
  float x = 0.3f;
  const float eps = 0.1f;
  Rng rng(7);
  s->Step(99, &eps, &x, 1, rng);
  EXPECT_NEAR(x, 0.2975814118756863, 1e-6);
}

TEST(Scheduler, DdimWithEtaIsStochasticAndSeeded) {
  auto s = Make(Cosine(), SamplerKind::kDdim, 10, 1.0f);
  float a = 0.3f, b = 0.3f, c = 0.3f;
  const float eps = 0.1f;
  Rng r1(3), r2(3), r3(4);
  s->Step(3, &eps, &a, 1, r1);
  s->Step(3, &eps, &b, 1, r2);
  s->Step(3, &eps, &c, 1, r3);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
}

}  // namespace
}  // namespace omnid
