#include "engine/composer.h"

#include <gtest/gtest.h>

#include <cmath>

namespace omnid {
namespace {

TEST(Composer, ConvexIsTheWeightedSum) {
  const std::vector<float> a{1, 2}, b{3, -2};
  std::vector<float> out(2);
  Compose(CompositionMode::kConvex, {a.data(), b.data()}, {0.25f, 0.75f}, 2, out.data());
  EXPECT_FLOAT_EQ(out[0], 2.5f);
  EXPECT_FLOAT_EQ(out[1], -1.0f);
}

TEST(Composer, LinearExtrapolatesWithNegativeWeights) {
  const std::vector<float> a{1, 2}, b{3, -2};
  std::vector<float> out(2);
  Compose(CompositionMode::kLinear, {a.data(), b.data()}, {1.5f, -0.5f}, 2, out.data());
  EXPECT_FLOAT_EQ(out[0], 0.0f);
  EXPECT_FLOAT_EQ(out[1], 4.0f);
}

TEST(Composer, SkippedExpertsContributeNothing) {
  const std::vector<float> a{1, 2};
  std::vector<float> out(2);
  Compose(CompositionMode::kConvex, {a.data(), nullptr}, {1.0f, 0.0f}, 2, out.data());
  EXPECT_FLOAT_EQ(out[0], 1.0f);
  EXPECT_FLOAT_EQ(out[1], 2.0f);
}

TEST(Composer, L2KeepsTheExpertsScale) {
  // Orthogonal unit-norm directions scaled 3 and 1: direction sum (0.5 each), scale 0.5*3+0.5*1.
  const std::vector<float> a{3, 0}, b{0, 1};
  std::vector<float> out(2);
  Compose(CompositionMode::kL2, {a.data(), b.data()}, {0.5f, 0.5f}, 2, out.data());
  EXPECT_FLOAT_EQ(out[0], 0.5f * 2.0f);
  EXPECT_FLOAT_EQ(out[1], 0.5f * 2.0f);
}

TEST(Composer, L2OfIdenticalExpertsIsThatExpert) {
  const std::vector<float> a{0.3f, -0.4f};
  std::vector<float> out(2);
  Compose(CompositionMode::kL2, {a.data(), a.data()}, {0.3f, 0.7f}, 2, out.data());
  EXPECT_NEAR(out[0], 0.3f, 1e-6);
  EXPECT_NEAR(out[1], -0.4f, 1e-6);
}

TEST(Composer, ParsesModeNames) {
  CompositionMode m;
  EXPECT_TRUE(ParseCompositionMode("l2", &m));
  EXPECT_EQ(m, CompositionMode::kL2);
  EXPECT_FALSE(ParseCompositionMode("geometric", &m));
}

}  // namespace
}  // namespace omnid
