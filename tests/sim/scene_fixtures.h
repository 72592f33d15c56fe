// Shared helpers for the simulator tests: environments, unprojection.
#pragma once

#include <gtest/gtest.h>

#include <array>
#include <memory>
#include <string>

#include "omnid/sim/env.h"

namespace omnid::sim::testing {

inline std::unique_ptr<TabletopEnv> MakeEnv(TaskKind task, Variant variant = Variant::kNominal,
                                            int size = 84, bool masks = false) {
  EnvConfig c;
  c.task = task;
  c.variant = variant;
  c.image_width = c.image_height = size;
  c.masks = masks;
  std::string error;
  auto env = TabletopEnv::Create(c, &error);
  EXPECT_NE(env, nullptr) << error;
  return env;
}

/// World point seen at pixel (u, v) with metric depth z, using the view's intrinsics and
/// world-from-camera extrinsics (OpenCV axes).
inline std::array<double, 3> Unproject(const CameraView& view, int u, int v, double z) {
  const auto& k = view.intrinsics;
  const double xc = (u - k.cx) / k.fx * z, yc = (v - k.cy) / k.fy * z;
  const auto& T = view.world_from_camera;
  return {T[0] * xc + T[1] * yc + T[2] * z + T[3], T[4] * xc + T[5] * yc + T[6] * z + T[7],
          T[8] * xc + T[9] * yc + T[10] * z + T[11]};
}

/// Pixel (u, v) and depth of a world point; depth <= 0 when behind the camera.
inline std::array<double, 3> Project(const CameraView& view, const std::array<double, 3>& p) {
  const auto& T = view.world_from_camera;
  const double d[3] = {p[0] - T[3], p[1] - T[7], p[2] - T[11]};
  // camera = R^T (p - t)
  const double xc = T[0] * d[0] + T[4] * d[1] + T[8] * d[2];
  const double yc = T[1] * d[0] + T[5] * d[1] + T[9] * d[2];
  const double zc = T[2] * d[0] + T[6] * d[1] + T[10] * d[2];
  const auto& k = view.intrinsics;
  return {k.fx * xc / zc + k.cx, k.fy * yc / zc + k.cy, zc};
}

}  // namespace omnid::sim::testing
