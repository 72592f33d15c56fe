#include "omnid/sim/stats.h"

#include <gtest/gtest.h>

namespace omnid::sim {
namespace {

TEST(Stats, WilsonIntervalMatchesTheClosedForm) {
  const auto [lo, hi] = WilsonInterval(95, 100);
  EXPECT_NEAR(lo, 0.8883, 1e-4);
  EXPECT_NEAR(hi, 0.9785, 1e-4);
  const auto [lo0, hi0] = WilsonInterval(0, 10);
  EXPECT_DOUBLE_EQ(lo0, 0.0);
  EXPECT_NEAR(hi0, 0.2775, 1e-4);
  const auto [lo1, hi1] = WilsonInterval(10, 10);
  EXPECT_NEAR(lo1, 0.7225, 1e-4);
  EXPECT_DOUBLE_EQ(hi1, 1.0);
}

TEST(Stats, PercentileInterpolatesLikeNumpy) {
  std::vector<double> v;
  for (int i = 100; i >= 1; --i) v.push_back(i);
  EXPECT_DOUBLE_EQ(Percentile(v, 50), 50.5);
  EXPECT_NEAR(Percentile(v, 99), 99.01, 1e-9);
  EXPECT_DOUBLE_EQ(Percentile(v, 0), 1.0);
  EXPECT_DOUBLE_EQ(Percentile({}, 50), 0.0);
}

}  // namespace
}  // namespace omnid::sim
