#include "omnid/sim/env.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "scene_fixtures.h"

namespace omnid::sim {
namespace {

using testing::MakeEnv;

TEST(Env, ResetFromASeedIsExactlyReproducible) {
  auto a = MakeEnv(TaskKind::kStack);
  auto b = MakeEnv(TaskKind::kStack);
  a->Reset(42);
  b->Reset(7);
  b->Reset(42);
  EXPECT_EQ(a->State(), b->State());
  for (int i = 0; i < 5; ++i) {
    const Action act = {0.02f * i, -0.01f * i, 0.2f, i > 2 ? 1.f : -1.f};
    a->Step(act);
    b->Step(act);
  }
  EXPECT_EQ(a->State(), b->State());
  b->Reset(43);
  a->Reset(42);
  EXPECT_NE(a->State(), b->State());
}

TEST(Env, RenderedFramesAreReproducible) {
  auto a = MakeEnv(TaskKind::kLift, Variant::kDepthNoise);
  a->Reset(3);
  const ObservationFrame f1 = a->Observe(true);
  a->Reset(3);
  const ObservationFrame f2 = a->Observe(true);
  ASSERT_EQ(f1.views.size(), f2.views.size());
  for (size_t i = 0; i < f1.views.size(); ++i) {
    EXPECT_EQ(f1.views[i].rgb, f2.views[i].rgb);
    EXPECT_EQ(f1.views[i].depth, f2.views[i].depth);
  }
}

TEST(Env, ACameraSubsetRendersOnlyThoseCamerasAndTheSameImages) {
  auto all = MakeEnv(TaskKind::kLift, Variant::kDepthNoise);
  auto some = MakeEnv(TaskKind::kLift, Variant::kDepthNoise);
  all->Reset(5);
  some->Reset(5);
  // Two frames, so that the second frame's depth noise would show a stream shared between cameras.
  for (int k = 0; k < 2; ++k) {
    const ObservationFrame f = all->Observe(true);
    const ObservationFrame g = some->Observe(true, {"side"});
    ASSERT_EQ(g.views.size(), 1u);
    ASSERT_NE(f.View("side"), nullptr);
    ASSERT_NE(g.View("side"), nullptr);
    EXPECT_EQ(g.View("front"), nullptr);
    EXPECT_EQ(g.View("side")->rgb, f.View("side")->rgb);
    EXPECT_EQ(g.View("side")->depth, f.View("side")->depth) << "frame " << k;
  }
}

TEST(Env, SkippingAFramesImagesLeavesLaterImagesAsIfItWasRendered) {
  auto rendered = MakeEnv(TaskKind::kLift, Variant::kDepthNoise);
  auto skipped = MakeEnv(TaskKind::kLift, Variant::kDepthNoise);
  auto unadvanced = MakeEnv(TaskKind::kLift, Variant::kDepthNoise);
  for (auto* e : {rendered.get(), skipped.get(), unadvanced.get()}) e->Reset(8);
  for (int k = 0; k < 3; ++k) {
    rendered->Observe(true, {"front", "side"});
    EXPECT_TRUE(skipped->Observe(false).views.empty());
    skipped->SkipImages({"front", "side"});
    unadvanced->Observe(false);
  }
  const ObservationFrame a = rendered->Observe(true, {"front", "side"});
  const ObservationFrame b = skipped->Observe(true, {"front", "side"});
  const ObservationFrame c = unadvanced->Observe(true, {"front", "side"});
  for (const char* cam : {"front", "side"}) {
    EXPECT_EQ(a.View(cam)->depth, b.View(cam)->depth) << cam;
    // Without SkipImages the noise stream is behind: the frame differs (the check can fail).
    EXPECT_NE(a.View(cam)->depth, c.View(cam)->depth) << cam;
  }
}

TEST(Env, ObjectLayoutOfASeedIsTheSameInEveryVariant) {
  auto nominal = MakeEnv(TaskKind::kStack);
  nominal->Reset(11);
  const ObservationFrame n = nominal->Observe(false);
  for (Variant v : AllVariants()) {
    auto env = MakeEnv(TaskKind::kStack, v);
    env->Reset(11);
    const ObservationFrame f = env->Observe(false);
    for (size_t i = 0; i < n.objects.size(); ++i)
      for (int c = 0; c < 3; ++c)
        EXPECT_DOUBLE_EQ(f.objects[i].pos[c], n.objects[i].pos[c]) << VariantName(v);
  }
}

TEST(Env, ProprioReportsGripPointAndOpening) {
  auto env = MakeEnv(TaskKind::kLift);
  env->SetGripper({0.1, -0.05, 0.2}, 0.06);
  env->Forward();
  const ObservationFrame f = env->Observe(false);
  EXPECT_NEAR(f.eef_pos[0], 0.1, 1e-6);
  EXPECT_NEAR(f.eef_pos[1], -0.05, 1e-6);
  EXPECT_NEAR(f.eef_pos[2], 0.2, 1e-6);
  EXPECT_NEAR(f.gripper, 0.06, 1e-6);
  const auto p = f.Proprio();
  EXPECT_FLOAT_EQ(p[3], f.gripper);
}

TEST(Env, StepMovesTheGripperToTheTarget) {
  auto env = MakeEnv(TaskKind::kLift);
  env->Reset(0);
  for (int i = 0; i < 20; ++i) env->Step({0.05f, 0.05f, 0.25f, 1.f});
  const ObservationFrame f = env->Observe(false);
  EXPECT_NEAR(f.eef_pos[0], 0.05, 0.005);
  EXPECT_NEAR(f.eef_pos[1], 0.05, 0.005);
  EXPECT_NEAR(f.eef_pos[2], 0.25, 0.005);
  EXPECT_LT(f.gripper, 0.005);  // closed on nothing
}

TEST(Env, LiftSucceedsOnlyWhenTheCubeIsFourCentimetresUp) {
  auto env = MakeEnv(TaskKind::kLift);
  env->Reset(0);
  EXPECT_FALSE(env->Success());
  env->SetObjectPose("cube", {0, 0, kCubeHalf + 0.039});
  env->Forward();
  EXPECT_FALSE(env->Success());
  env->SetObjectPose("cube", {0, 0, kCubeHalf + 0.041});
  env->Forward();
  EXPECT_TRUE(env->Success());
}

TEST(Env, StackSucceedsWhenRedRestsOnBlueAndIsReleased) {
  auto env = MakeEnv(TaskKind::kStack);
  env->Reset(0);
  EXPECT_FALSE(env->Success());
  env->SetObjectPose("cube_blue", {0.02, 0.03, kBaseHalf});
  env->SetObjectPose("cube_red", {0.025, 0.028, 2 * kBaseHalf + kCubeHalf - 0.0005});
  env->SetGripper({-0.2, -0.2, 0.3}, 0.08);
  env->Forward();
  EXPECT_TRUE(env->Success());

  // Still held: fingers squeeze the red cube.
  env->SetGripper({0.025, 0.028, 2 * kBaseHalf + kCubeHalf}, 2 * kCubeHalf - 0.002);
  env->Forward();
  EXPECT_FALSE(env->Success());

  // Blue on red is the wrong way round.
  env->SetGripper({-0.2, -0.2, 0.3}, 0.08);
  env->SetObjectPose("cube_red", {0.02, 0.03, kCubeHalf});
  env->SetObjectPose("cube_blue", {0.02, 0.03, 2 * kCubeHalf + kBaseHalf - 0.0005});
  env->Forward();
  EXPECT_FALSE(env->Success());

  // Side by side.
  env->SetObjectPose("cube_blue", {0.02, 0.03, kBaseHalf});
  env->SetObjectPose("cube_red", {0.02, 0.1, kCubeHalf});
  env->Forward();
  EXPECT_FALSE(env->Success());
}

TEST(Env, SubgoalIsAGraspForLiftAndAHeldRaisedRedCubeForStack) {
  auto lift = MakeEnv(TaskKind::kLift);
  lift->Reset(0);
  lift->SetObjectPose("cube", {0.0, 0.0, kCubeHalf});
  lift->SetGripper({-0.2, -0.2, 0.3}, 0.08);
  lift->Forward();
  EXPECT_FALSE(lift->SubgoalReached());
  lift->SetGripper({0.0, 0.0, kCubeHalf}, 2 * kCubeHalf - 0.002);  // both fingers squeeze it
  lift->Forward();
  EXPECT_TRUE(lift->SubgoalReached());
  EXPECT_FALSE(lift->Success());

  auto stack = MakeEnv(TaskKind::kStack);
  stack->Reset(0);
  stack->SetObjectPose("cube_blue", {0.1, 0.1, kBaseHalf});
  stack->SetObjectPose("cube_red", {0.0, 0.0, kCubeHalf});
  stack->SetGripper({0.0, 0.0, kCubeHalf}, 2 * kCubeHalf - 0.002);  // held on the table: not yet
  stack->Forward();
  EXPECT_FALSE(stack->SubgoalReached());
  stack->SetObjectPose("cube_red", {0.0, 0.0, kCubeHalf + 0.03});
  stack->SetGripper({0.0, 0.0, kCubeHalf + 0.03}, 2 * kCubeHalf - 0.002);  // held 3 cm up
  stack->Forward();
  EXPECT_TRUE(stack->SubgoalReached());
  stack->SetGripper({-0.2, -0.2, 0.3}, 0.08);  // raised but not held (a cube in the air)
  stack->Forward();
  EXPECT_FALSE(stack->SubgoalReached());
  EXPECT_EQ(SubgoalName(TaskKind::kStack), "pick");
  EXPECT_EQ(SubgoalName(TaskKind::kLift), "grasp");
}

TEST(Env, PushSucceedsWhenTheCubeIsInTheTargetRegion) {
  auto env = MakeEnv(TaskKind::kPush);
  env->Reset(5);
  EXPECT_FALSE(env->Success());
  const auto t = env->push_target();
  env->SetObjectPose("cube", {t[0] + 0.02, t[1], kCubeHalf});
  env->Forward();
  EXPECT_TRUE(env->Success());
  env->SetObjectPose("cube", {t[0] + 0.04, t[1], kCubeHalf});
  env->Forward();
  EXPECT_FALSE(env->Success());
}

double MeanAbsDiff(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += std::abs(int(a[i]) - int(b[i]));
  return s / a.size();
}

TEST(Env, EveryVariantChangesWhatTheCamerasSee) {
  auto nominal = MakeEnv(TaskKind::kLift);
  nominal->Reset(2);
  const ObservationFrame n = nominal->Observe(true);
  for (Variant v : AllVariants()) {
    if (v == Variant::kNominal) continue;
    auto env = MakeEnv(TaskKind::kLift, v);
    env->Reset(2);
    const ObservationFrame f = env->Observe(true);
    const CameraView& a = n.views[0];
    const CameraView& b = f.views[0];
    if (v == Variant::kDepthNoise) {
      EXPECT_EQ(a.rgb, b.rgb);
      int dropped = 0;
      for (float z : b.depth) dropped += z == 0.f;
      EXPECT_GT(dropped, 0.01 * b.depth.size());
      EXPECT_LT(dropped, 0.4 * b.depth.size());
      EXPECT_NE(a.depth, b.depth);
    } else if (v == Variant::kDeadDepth) {
      EXPECT_EQ(a.rgb, b.rgb);
      EXPECT_EQ(std::count(b.depth.begin(), b.depth.end(), 0.f), long(b.depth.size()));
      EXPECT_EQ(n.views[1].depth, f.views[1].depth);  // only the front camera dies
    } else if (v == Variant::kMaskNoise) {  // only masks change, and none are rendered here
      EXPECT_EQ(a.rgb, b.rgb);
      EXPECT_EQ(a.depth, b.depth);
      EXPECT_TRUE(b.mask.empty());
    } else if (v == Variant::kDeadRgb) {
      EXPECT_EQ(std::count(b.rgb.begin(), b.rgb.end(), 0), long(b.rgb.size()));
      EXPECT_EQ(a.depth, b.depth);
      EXPECT_EQ(n.views[1].rgb, f.views[1].rgb);
    } else {
      EXPECT_GT(MeanAbsDiff(a.rgb, b.rgb), 0.5) << VariantName(v);
    }
    if (v == Variant::kCameraShift) {
      double moved = 0;
      for (int c : {3, 7, 11})
        moved += std::pow(a.world_from_camera[c] - b.world_from_camera[c], 2);
      EXPECT_GT(std::sqrt(moved), 0.009);
      EXPECT_LT(std::sqrt(moved), 0.031);
    }
  }
}

long CountLabel(const CameraView& v, std::uint8_t label) {
  return long(std::count(v.mask.begin(), v.mask.end(), label));
}

TEST(Env, MasksLabelEachTaskObjectWhereItIsDrawn) {
  auto env = MakeEnv(TaskKind::kStack, Variant::kNominal, 84, /*masks=*/true);
  env->Reset(4);
  const ObservationFrame f = env->Observe(true);
  const CameraView* front = f.View("front");
  ASSERT_NE(front, nullptr);
  ASSERT_EQ(front->mask.size(), 84u * 84u);
  // Both blocks are in view; the blue 7 cm block covers more pixels than the red 5 cm cube.
  const long red = CountLabel(*front, 1), blue = CountLabel(*front, 2);
  EXPECT_GT(red, 10);
  EXPECT_GT(blue, red);
  for (std::uint8_t m : front->mask) EXPECT_LE(m, 2);
  // Each label sits where its object projects: the mask at the projected centre of the red
  // cube's top face is 1, at the blue block's 2.
  for (size_t i = 0; i < 2; ++i) {
    const ObjectPose& o = f.objects[i];
    const double below_top = i == 0 ? 0.02 : 0.03;  // half sizes 2.5 and 3.5 cm, less 5 mm
    const auto uvz = testing::Project(*front, {o.pos[0], o.pos[1], o.pos[2] + below_top});
    const int u = int(std::lround(uvz[0])), v = int(std::lround(uvz[1]));
    ASSERT_TRUE(u >= 0 && v >= 0 && u < 84 && v < 84);
    EXPECT_EQ(front->mask[size_t(v) * 84 + size_t(u)], i + 1) << o.name;
  }
  // Without the flag no mask is rendered, and the images do not change with it.
  auto plain = MakeEnv(TaskKind::kStack);
  plain->Reset(4);
  const ObservationFrame g = plain->Observe(true);
  EXPECT_TRUE(g.View("front")->mask.empty());
  EXPECT_EQ(g.View("front")->rgb, front->rgb);
  EXPECT_EQ(g.View("front")->depth, front->depth);
}

TEST(Env, DistractorsAreNotInTheMask) {
  auto nominal = MakeEnv(TaskKind::kLift, Variant::kNominal, 84, true);
  auto cluttered = MakeEnv(TaskKind::kLift, Variant::kDistractors, 84, true);
  nominal->Reset(6);
  cluttered->Reset(6);
  const ObservationFrame n = nominal->Observe(true), c = cluttered->Observe(true);
  // The same cube, labelled alike (a distractor may hide a few of its pixels, never add any).
  EXPECT_GT(CountLabel(*n.View("front"), 1), 10);
  EXPECT_LE(CountLabel(*c.View("front"), 1), CountLabel(*n.View("front"), 1));
  for (std::uint8_t m : c.View("front")->mask) EXPECT_LE(m, 1);
}

TEST(Env, MaskNoiseDropsShiftsOrErodesAndIsReproducible) {
  auto clean = MakeEnv(TaskKind::kStack, Variant::kNominal, 84, true);
  auto noisy = MakeEnv(TaskKind::kStack, Variant::kMaskNoise, 84, true);
  auto again = MakeEnv(TaskKind::kStack, Variant::kMaskNoise, 84, true);
  int changed = 0, dropped = 0, frames = 0;
  for (std::uint64_t seed = 0; seed < 6; ++seed) {
    clean->Reset(seed);
    noisy->Reset(seed);
    again->Reset(seed);
    for (int k = 0; k < 4; ++k) {
      const ObservationFrame a = clean->Observe(true, {"front"});
      const ObservationFrame b = noisy->Observe(true, {"front"});
      const ObservationFrame c = again->Observe(true, {"front"});
      EXPECT_EQ(b.View("front")->mask, c.View("front")->mask);
      EXPECT_EQ(a.View("front")->rgb, b.View("front")->rgb);  // images stay nominal
      changed += a.View("front")->mask != b.View("front")->mask;
      for (std::uint8_t label : {1, 2}) {
        const long na = CountLabel(*a.View("front"), label),
                   nb = CountLabel(*b.View("front"), label);
        EXPECT_LE(nb, na);  // shifting and eroding never grow a mask
        dropped += na > 0 && nb == 0;
      }
      ++frames;
    }
  }
  EXPECT_GT(changed, frames / 2);
  EXPECT_GT(dropped, 0);  // 15 % per object and frame: 48 draws
  EXPECT_LT(dropped, frames);
}

TEST(Env, SkippingMaskFramesKeepsTheMaskNoiseStream) {
  auto rendered = MakeEnv(TaskKind::kLift, Variant::kMaskNoise, 84, true);
  auto skipped = MakeEnv(TaskKind::kLift, Variant::kMaskNoise, 84, true);
  rendered->Reset(9);
  skipped->Reset(9);
  for (int k = 0; k < 3; ++k) {
    rendered->Observe(true, {"front"});
    skipped->SkipImages({"front"});
  }
  EXPECT_EQ(rendered->Observe(true, {"front"}).View("front")->mask,
            skipped->Observe(true, {"front"}).View("front")->mask);
}

TEST(Env, ACameraCanBeRenderedAtItsOwnSize) {
  EnvConfig c;
  c.task = TaskKind::kLift;
  c.camera_sizes["front"] = 168;  // a dual-resolution expert's high-resolution view
  c.masks = true;
  std::string error;
  auto env = TabletopEnv::Create(c, &error);
  ASSERT_NE(env, nullptr) << error;
  env->Reset(3);
  const ObservationFrame f = env->Observe(true);
  const CameraView* front = f.View("front");
  ASSERT_EQ(front->intrinsics.width, 168);
  EXPECT_EQ(front->rgb.size(), 168u * 168u * 3u);
  EXPECT_EQ(front->mask.size(), 168u * 168u);
  EXPECT_EQ(f.View("side")->intrinsics.width, 84);  // the others keep theirs
  // The same camera, twice the focal length in pixels: the same field of view.
  auto small = testing::MakeEnv(TaskKind::kLift);
  small->Reset(3);
  const CameraView* f84 = small->Observe(true).View("front");
  EXPECT_NEAR(front->intrinsics.fx, 2 * f84->intrinsics.fx, 1e-9);
  // Its 2x2 block means match the 84 x 84 rendering closely (rasterization differs at edges).
  double diff = 0;
  for (int r = 0; r < 84; ++r)
    for (int col = 0; col < 84; ++col)
      for (int ch = 0; ch < 3; ++ch) {
        int sum = 0;
        for (int dr = 0; dr < 2; ++dr)
          for (int dc = 0; dc < 2; ++dc)
            sum += front->rgb[((2 * r + dr) * 168 + 2 * col + dc) * 3 + ch];
        diff += std::abs(sum / 4.0 - f84->rgb[(r * 84 + col) * 3 + ch]);
      }
  EXPECT_LT(diff / (84 * 84 * 3), 6.0);
}

}  // namespace
}  // namespace omnid::sim
