#include "engine/weights.h"

#include <gtest/gtest.h>

#include "policy_fixture.h"

namespace omnid {
namespace {

using test::MustLoad;

TEST(Weights, UnnamedExpertsGetZero) {
  auto p = MustLoad("policies/gab.yaml");
  std::vector<float> w;
  ASSERT_TRUE(WeightsFromMap(*p, {{"gb", 2.0f}}, CompositionMode::kConvex, "weights", &w).ok());
  EXPECT_EQ(w, (std::vector<float>{0.0f, 2.0f}));
}

TEST(Weights, UnknownExpertIsNamed) {
  auto p = MustLoad("policies/gab.yaml");
  std::vector<float> w;
  Status s = WeightsFromMap(*p, {{"gz", 1.0f}}, CompositionMode::kConvex, "weights", &w);
  ASSERT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(), "weights[\"gz\"]: policy 'gab' has no expert 'gz' (experts: ga, gb)");
}

TEST(Weights, NegativeRefusedInConvexAllowedInLinear) {
  auto p = MustLoad("policies/gab.yaml");
  std::vector<float> w;
  Status s =
      WeightsFromMap(*p, {{"ga", -0.5f}, {"gb", 1.5f}}, CompositionMode::kConvex, "weights", &w);
  ASSERT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("weights[\"ga\"]: negative weight"), std::string::npos) << s.message();
  EXPECT_TRUE(
      WeightsFromMap(*p, {{"ga", -0.5f}, {"gb", 1.5f}}, CompositionMode::kLinear, "weights", &w)
          .ok());
}

TEST(Weights, AllZeroRefused) {
  auto p = MustLoad("policies/gab.yaml");
  std::vector<float> w;
  Status s =
      WeightsFromMap(*p, {{"ga", 0.0f}, {"gb", 0.0f}}, CompositionMode::kConvex, "weights", &w);
  EXPECT_EQ(s.message(), "weights: all weights are zero");
}

TEST(Weights, ConvexRenormalizesOverAvailableExperts) {
  std::vector<float> w{0.2f, 0.3f, 0.5f};
  ASSERT_TRUE(RenormalizeAvailable(CompositionMode::kConvex, {true, false, true}, &w).ok());
  EXPECT_NEAR(w[0], 0.2f / 0.7f, 1e-6);
  EXPECT_EQ(w[1], 0.0f);
  EXPECT_NEAR(w[2], 0.5f / 0.7f, 1e-6);
}

TEST(Weights, LinearKeepsItsSumWhenAnExpertIsDropped) {
  std::vector<float> w{1.5f, -0.5f, 0.0f};
  ASSERT_TRUE(RenormalizeAvailable(CompositionMode::kLinear, {true, true, false}, &w).ok());
  EXPECT_EQ(w, (std::vector<float>{1.5f, -0.5f, 0.0f}));
  std::vector<float> v{1.5f, -0.5f};
  ASSERT_TRUE(RenormalizeAvailable(CompositionMode::kLinear, {true, false}, &v).ok());
  EXPECT_NEAR(v[0], 1.0f, 1e-6);
}

TEST(Weights, NothingLeftIsAnError) {
  std::vector<float> w{1.0f, 0.0f};
  EXPECT_FALSE(RenormalizeAvailable(CompositionMode::kConvex, {false, true}, &w).ok());
}

TEST(Weights, PolicyDefaultsAndProfilesInExpertOrder) {
  auto p = MustLoad("policies/gab.yaml");
  EXPECT_EQ(p->default_weights(), (std::vector<float>{0.5f, 0.5f}));
  EXPECT_EQ(p->profiles().at("mostly_b"), (std::vector<float>{0.25f, 0.75f}));
}

}  // namespace
}  // namespace omnid
