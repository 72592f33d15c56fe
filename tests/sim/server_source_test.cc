#include "omnid/sim/server_source.h"

#include <gtest/gtest.h>

namespace omnid::sim {
namespace {

TEST(ServerSource, ParsesWeightsAsNamesAndNumbers) {
  std::map<std::string, double> w;
  std::string error;
  ASSERT_TRUE(ParseWeights("rgb=0.7,depth=0.3", &w, &error)) << error;
  EXPECT_EQ(w.size(), 2u);
  EXPECT_DOUBLE_EQ(w["rgb"], 0.7);
  EXPECT_DOUBLE_EQ(w["depth"], 0.3);
  ASSERT_TRUE(ParseWeights("", &w, &error));
  EXPECT_TRUE(w.empty());
}

TEST(ServerSource, ThePolicyAsksForMasksAndLargerCamerasOnly) {
  ServerPolicyFacts facts;
  facts.cameras = {"front", "wrist"};
  facts.camera_mask = {true, false};
  facts.camera_width = {168, 64};  // front: a dual-resolution expert's 2x; wrist: smaller
  facts.needs_masks = true;
  EnvConfig env;  // 84 x 84
  AskedFor(facts, &env);
  EXPECT_TRUE(env.masks);
  EXPECT_EQ(env.CameraSize("front"), (std::pair<int, int>{168, 168}));
  EXPECT_EQ(env.CameraSize("wrist"), (std::pair<int, int>{84, 84}));  // never smaller
  EXPECT_EQ(env.CameraSize("side"), (std::pair<int, int>{84, 84}));
  EXPECT_EQ(env.camera_sizes.size(), 1u);
  ServerPolicyFacts plain;
  plain.cameras = {"front"};
  plain.camera_mask = {false};
  plain.camera_width = {84};
  EnvConfig e2;
  AskedFor(plain, &e2);
  EXPECT_FALSE(e2.masks);
  EXPECT_TRUE(e2.camera_sizes.empty());
}

TEST(ServerSource, RefusesMalformedWeights) {
  std::map<std::string, double> w;
  std::string error;
  EXPECT_FALSE(ParseWeights("rgb", &w, &error));
  EXPECT_FALSE(ParseWeights("rgb=abc", &w, &error));
  EXPECT_NE(error.find("rgb"), std::string::npos);
  EXPECT_FALSE(ParseWeights("rgb=1,rgb=2", &w, &error));
  EXPECT_FALSE(ParseWeights("=1", &w, &error));
  EXPECT_FALSE(ParseWeights("a=inf", &w, &error));
}

TEST(ServerSource, SaysWhenTheServerCannotBeReached) {
  ServerSourceOptions o;
  o.target = "127.0.0.1:1";  // nothing listens on port 1
  o.policy = "some_policy";
  o.timeout_s = 0.5;
  std::string error;
  EXPECT_FALSE(MakeServerSourceFactory(o, &error));
  EXPECT_NE(error.find("cannot reach omnid-server at 127.0.0.1:1"), std::string::npos) << error;
}

TEST(ServerSource, RefusesAnUnknownImageEncoding) {
  ServerSourceOptions o;
  o.target = "127.0.0.1:1";
  o.image_encoding = "webp";
  std::string error;
  EXPECT_FALSE(MakeServerSourceFactory(o, &error));
  EXPECT_NE(error.find("--image-encoding"), std::string::npos) << error;
}

}  // namespace
}  // namespace omnid::sim
