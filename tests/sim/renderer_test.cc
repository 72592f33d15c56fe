#include "omnid/sim/renderer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "scene_fixtures.h"

namespace omnid::sim {
namespace {

using testing::MakeEnv;
using testing::Project;
using testing::Unproject;

constexpr double kCubeX = 0.05, kCubeY = -0.03;

// The same tests run once per GL backend: omnid_sim_tests uses the process default (OSMesa on
// a machine without a GPU), omnid_sim_egl_tests forces EGL and skips where EGL cannot start.
class RendererTest : public ::testing::Test {
 protected:
  void SetUp() override {
#ifdef OMNID_SIM_TEST_EGL
    const std::string backend = RenderingBackend();
    if (backend != "egl") GTEST_SKIP() << "EGL backend " << backend;
#endif
  }
};

// A lift scene with the cube at a known place, axis-aligned, and the gripper parked where it
// hides nothing from the fixed cameras (for the wrist camera: straight above the cube).
ObservationFrame KnownScene(TabletopEnv& env, bool gripper_above_cube) {
  env.Reset(0);
  env.SetObjectPose("cube", {kCubeX, kCubeY, kCubeHalf});
  if (gripper_above_cube)
    env.SetGripper({kCubeX, kCubeY, 0.25}, 0.08);
  else
    env.SetGripper({-0.22, 0.22, 0.38}, 0.08);
  env.Forward();
  return env.Observe(true);
}

TEST_F(RendererTest, ImagesOfEveryCameraAreNotBlank) {
  auto env = MakeEnv(TaskKind::kLift);
  const ObservationFrame f = KnownScene(*env, false);
  ASSERT_EQ(f.views.size(), 3u);
  for (const CameraView& v : f.views) {
    ASSERT_EQ(v.rgb.size(), 84u * 84u * 3u) << v.name;
    ASSERT_EQ(v.depth.size(), 84u * 84u) << v.name;
    const auto [lo, hi] = std::minmax_element(v.rgb.begin(), v.rgb.end());
    EXPECT_GT(*hi - *lo, 60) << v.name << " looks blank";
    // The red cube is visible in the fixed cameras: some strongly red pixels.
    if (v.name != "wrist") {
      int red = 0;
      for (size_t i = 0; i < v.rgb.size(); i += 3)
        red += v.rgb[i] > 120 && v.rgb[i + 1] < 80 && v.rgb[i + 2] < 80;
      EXPECT_GT(red, 5) << v.name << " does not show the red cube";
    }
  }
}

TEST_F(RendererTest, DepthIsMetricAndWithinTheScene) {
  auto env = MakeEnv(TaskKind::kLift);
  const ObservationFrame f = KnownScene(*env, false);
  for (const CameraView& v : f.views) {
    float lo = 1e9f, hi = 0.f;
    int empty = 0;
    for (float z : v.depth) {
      if (z == 0.f) {
        ++empty;  // nothing drawn: no reading
        continue;
      }
      lo = std::min(lo, z);
      hi = std::max(hi, z);
    }
    EXPECT_LT(empty, static_cast<int>(v.depth.size() / 50)) << v.name;
    EXPECT_GT(lo, 0.01f) << v.name;  // nothing nearer than the near plane
    EXPECT_LT(hi, 3.0f) << v.name;   // floor and walls are within 3 m
    EXPECT_GT(hi - lo, 0.05f) << v.name;
  }
}

TEST_F(RendererTest, IntrinsicsFollowFovyAndImageSize) {
  const CameraIntrinsics k = IntrinsicsFromFovy(90.0, 84, 84);
  EXPECT_NEAR(k.fy, 42.0, 1e-9);
  EXPECT_NEAR(k.fx, 42.0, 1e-9);
  EXPECT_NEAR(k.cx, 41.5, 1e-9);
  EXPECT_NEAR(k.cy, 41.5, 1e-9);
}

TEST_F(RendererTest, LinearizedDepthSpansNearToFar) {
  EXPECT_NEAR(LinearizeDepth(0.f, 0.01, 5.0), 0.01, 1e-6);
  EXPECT_NEAR(LinearizeDepth(1.f, 0.01, 5.0), 5.0, 1e-3);
}

// Unprojecting every pixel puts the cube's top face at z = 5 cm over its footprint and the
// table at z = 0 around it, within 3 mm, in every camera.
TEST_F(RendererTest, UnprojectedDepthFindsCubeTopAndTable) {
  auto env = MakeEnv(TaskKind::kLift);
  for (bool above : {false, true}) {
    const ObservationFrame f = KnownScene(*env, above);
    for (const CameraView& v : f.views) {
      if ((v.name == "wrist") != above) continue;
      int top = 0, table = 0;
      double worst_top = 0, worst_table = 0;
      for (int r = 0; r < v.intrinsics.height; ++r) {
        for (int c = 0; c < v.intrinsics.width; ++c) {
          const auto p = Unproject(v, c, r, v.depth[r * v.intrinsics.width + c]);
          if (p[2] > 0.15 || p[2] < -0.1) continue;  // gripper, mast, floor
          const double dx = std::fabs(p[0] - kCubeX), dy = std::fabs(p[1] - kCubeY);
          const double inset = kCubeHalf - 0.004, outset = kCubeHalf + 0.02;
          if (dx < inset && dy < inset) {
            ++top;
            worst_top = std::max(worst_top, std::fabs(p[2] - 2 * kCubeHalf));
          } else if ((dx > outset || dy > outset) && std::fabs(p[0]) < 0.3 &&
                     std::fabs(p[1]) < 0.3) {
            ++table;
            worst_table = std::max(worst_table, std::fabs(p[2]));
          }
        }
      }
      EXPECT_GT(top, 8) << v.name;
      EXPECT_GT(table, 500) << v.name;
      EXPECT_LT(worst_top, 0.003) << v.name;
      EXPECT_LT(worst_table, 0.003) << v.name;

      // And the cube's top centre projects onto a pixel whose depth unprojects next to it.
      const auto uvz = Project(v, {kCubeX, kCubeY, 2 * kCubeHalf});
      const int u = static_cast<int>(std::lround(uvz[0])),
                w = static_cast<int>(std::lround(uvz[1]));
      ASSERT_TRUE(u >= 0 && u < v.intrinsics.width && w >= 0 && w < v.intrinsics.height) << v.name;
      const auto p = Unproject(v, u, w, v.depth[w * v.intrinsics.width + u]);
      EXPECT_NEAR(p[2], 2 * kCubeHalf, 0.003) << v.name;
      EXPECT_NEAR(p[0], kCubeX, 0.01) << v.name;
      EXPECT_NEAR(p[1], kCubeY, 0.01) << v.name;
    }
  }
}

TEST_F(RendererTest, ExtrinsicsUseOpenCvAxes) {
  auto env = MakeEnv(TaskKind::kLift);
  const ObservationFrame f = KnownScene(*env, true);
  const CameraView* front = f.View("front");
  ASSERT_NE(front, nullptr);
  // The front camera sits at +x looking back at the table: its z (forward) axis points to -x and
  // down, its y (down in the image) axis has a negative world-z component.
  const auto& T = front->world_from_camera;
  EXPECT_LT(T[2], -0.5);  // z axis, world x component
  EXPECT_LT(T[10], 0.0);  // z axis, world z component
  EXPECT_LT(T[9], 0.0);   // y axis, world z component
  EXPECT_GT(T[11], 0.3);  // camera height
  // The table centre appears in the lower half of the image (v > cy) only if y points down.
  const auto uvz = Project(*front, {0.2, 0.0, 0.0});
  EXPECT_GT(uvz[1], front->intrinsics.cy);
  EXPECT_NEAR(uvz[0], front->intrinsics.cx, 1.0);
}

}  // namespace
}  // namespace omnid::sim
