#include "omnid/sim/sweep.h"

#include <gtest/gtest.h>

namespace omnid::sim {
namespace {

TEST(WeightGrid, TwoExpertsGoFromZeroToOne) {
  std::string error;
  const auto g = WeightGrid({"a", "b"}, 0.25, &error);
  ASSERT_EQ(g.size(), 5u) << error;
  EXPECT_DOUBLE_EQ(g[0].at("a"), 0.0);
  EXPECT_DOUBLE_EQ(g[1].at("a"), 0.25);
  EXPECT_DOUBLE_EQ(g[1].at("b"), 0.75);
  EXPECT_DOUBLE_EQ(g[4].at("a"), 1.0);
}

TEST(WeightGrid, ThreeExpertsCoverTheSimplex) {
  std::string error;
  const auto g = WeightGrid({"a", "b", "c"}, 0.5, &error);
  ASSERT_EQ(g.size(), 6u) << error;  // (k+1)(k+2)/2 for k = 2
  for (const auto& p : g) EXPECT_NEAR(p.at("a") + p.at("b") + p.at("c"), 1.0, 1e-12);
}

TEST(WeightGrid, RefusesBadStepsAndCounts) {
  std::string error;
  EXPECT_TRUE(WeightGrid({"a", "b"}, 0.3, &error).empty());
  EXPECT_NE(error.find("--grid"), std::string::npos);
  EXPECT_TRUE(WeightGrid({"a"}, 0.5, &error).empty());
  EXPECT_NE(error.find("two or three"), std::string::npos);
}

TEST(PlotSweep, DrawsAPicture) {
  SweepResult r{"nominal", {{"a", 0.5}, {"b", 0.5}}, {}};
  r.summary.success_rate = 0.5;
  r.summary.wilson_high = 0.8;
  const cv::Mat img = PlotSweep({"a", "b"}, {r}, "t");
  ASSERT_FALSE(img.empty());
  EXPECT_LT(cv::mean(img)[0], 255.0);  // something was drawn on the white canvas
}

}  // namespace
}  // namespace omnid::sim
