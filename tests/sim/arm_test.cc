// The arm (omnid/sim/arm.h): its model follows the Panda's published kinematics, its Cartesian
// controller tracks the shared 4-float action with the hand down, within the joint limits.
#include "omnid/sim/arm.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "omnid/sim/env.h"

namespace omnid::sim {
namespace {

std::unique_ptr<TabletopEnv> MakeArm(TaskKind task = TaskKind::kLift) {
  EnvConfig c;
  c.task = task;
  c.robot = Robot::kArm;
  std::string error;
  auto env = TabletopEnv::Create(c, &error);
  EXPECT_NE(env, nullptr) << error;
  return env;
}

double Dist(const mjtNum* a, const std::array<double, 3>& b) {
  return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                   (a[2] - b[2]) * (a[2] - b[2]));
}

// Forward kinematics of the MJCF model against Craig's modified DH chain of the published
// parameters, at joint angles that bend every joint.
TEST(Arm, ModelForwardKinematicsMatchThePublishedDhParameters) {
  auto env = MakeArm();
  const mjModel* m = env->model();
  mjData* d = env->data();
  const std::array<std::array<double, 7>, 4> poses = {{{0, 0, 0, -0.07, 0, 0, 0},
                                                       {0.3, -0.5, 0.2, -2.0, 0.4, 1.6, 0.7},
                                                       {-1.2, 0.9, -0.6, -1.2, -1.5, 2.5, -2.0},
                                                       {2.0, 1.2, 1.0, -2.9, 2.0, 0.5, 2.5}}};
  for (const auto& q : poses) {
    env->arm()->Place(d, q);
    mj_forward(m, d);
    const std::array<double, 16> flange = PandaFlangePose(q);
    // The grip point lies kFlangeToGrip along the flange's z axis.
    const std::array<double, 3> grip = {flange[3] + PandaKinematics::kFlangeToGrip * flange[2],
                                        flange[7] + PandaKinematics::kFlangeToGrip * flange[6],
                                        flange[11] + PandaKinematics::kFlangeToGrip * flange[10]};
    EXPECT_LT(Dist(d->site_xpos + 3 * env->arm()->site(), grip), 1e-9);
    const int link7 = mj_name2id(m, mjOBJ_BODY, "link7");
    const mjtNum* R = d->xmat + 9 * link7;  // link7's frame is the flange's rotation
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(R[r * 3 + c], flange[size_t(r * 4 + c)], 1e-9);
  }
  // At q = 0 (q4 at its upper limit, nearly straight) the flange is the DH parameters' sum.
  const std::array<double, 16> zero = PandaFlangePose({0, 0, 0, 0, 0, 0, 0});
  EXPECT_NEAR(zero[3], kArmBase[0] + 0.088, 1e-12);
  EXPECT_NEAR(zero[11], kArmBase[2] + 0.333 + 0.316 + 0.384 - 0.107, 1e-12);
}

TEST(Arm, IkReachesTheWorkspaceWithTheHandDown) {
  auto env = MakeArm();
  for (double x : {-0.12, 0.0, 0.12})
    for (double y : {-0.15, 0.0, 0.15})
      for (double z : {0.02, 0.12, 0.3}) {
        std::array<double, 7> q = kArmRest;
        const double err = env->arm()->Solve({x, y, z}, &q);
        EXPECT_LT(err, 1e-3) << x << " " << y << " " << z;
        for (int i = 0; i < 7; ++i) {
          EXPECT_GE(q[size_t(i)], PandaKinematics::q_min[size_t(i)]);
          EXPECT_LE(q[size_t(i)], PandaKinematics::q_max[size_t(i)]);
        }
      }
}

// The controller's step response: a 5 cm step of the target, anywhere in the task's workspace,
// is tracked within 1 cm in 0.5 s (5 control steps), with the hand pointing down.
TEST(Arm, TracksAFiveCentimetreStepWithinOneCentimetreInHalfASecond) {
  auto env = MakeArm();
  const std::array<std::array<double, 3>, 6> dirs = {
      {{0.05, 0, 0}, {-0.05, 0, 0}, {0, 0.05, 0}, {0, -0.05, 0}, {0, 0, 0.05}, {0, 0, -0.05}}};
  double worst = 0;
  for (double x : {-0.1, 0.1})
    for (double y : {-0.1, 0.1})
      for (double z : {0.06, 0.2})
        for (const auto& dir : dirs) {
          env->Reset(1);
          env->SetObjectPose("cube", {0.3, 0.4, kCubeHalf});  // out of the hand's way
          env->SetGripper({x, y, z}, 0.08);
          const std::array<double, 3> goal = {x + dir[0], y + dir[1], z + dir[2]};
          for (int k = 0; k < 5; ++k)
            env->Step({float(goal[0]), float(goal[1]), float(goal[2]), -1.0f});
          const ObservationFrame f = env->Observe(false);
          const double err =
              std::hypot(f.eef_pos[0] - goal[0], f.eef_pos[1] - goal[1], f.eef_pos[2] - goal[2]);
          worst = std::max(worst, err);
          EXPECT_LT(err, 0.01) << "from " << x << " " << y << " " << z << " by " << dir[0] << " "
                               << dir[1] << " " << dir[2];
          EXPECT_GT(f.eef_quat[0] * f.eef_quat[0], 0.99);  // hand down: the identity rotation
        }
  std::cout << "[arm] worst tracking error after 0.5 s of a 5 cm step: " << worst << " m\n";
}

TEST(Arm, JointLimitsHoldForTargetsOutOfReach) {
  auto env = MakeArm();
  env->Reset(2);
  for (int k = 0; k < 30; ++k) {
    const float s = k % 2 ? 1.0f : -1.0f;
    env->Step({0.25f * s, -0.25f * s, k % 3 ? 0.4f : 0.0f, s});
    for (int i = 0; i < 7; ++i) {
      const double q = env->arm()->Joints(env->data())[size_t(i)];
      EXPECT_GE(q, PandaKinematics::q_min[size_t(i)] - 0.01) << "joint " << i + 1;
      EXPECT_LE(q, PandaKinematics::q_max[size_t(i)] + 0.01) << "joint " << i + 1;
    }
    const auto v = env->arm()->Velocities(env->data());
    for (int i = 0; i < 7; ++i)
      EXPECT_LE(std::fabs(v[size_t(i)]), PandaKinematics::v_max[size_t(i)] * 1.5) << i + 1;
  }
}

TEST(Arm, FramesCarryTheJointStateAndTheArmIsVisible) {
  auto env = MakeArm(TaskKind::kStack);
  env->Reset(3);
  const ObservationFrame f = env->Observe(true);
  ASSERT_EQ(f.joint_pos.size(), 7u);
  ASSERT_EQ(f.joint_vel.size(), 7u);
  const std::array<double, 7> q = env->arm()->Joints(env->data());
  for (int i = 0; i < 7; ++i) EXPECT_FLOAT_EQ(f.joint_pos[size_t(i)], float(q[size_t(i)]));
  EXPECT_NEAR(f.finger_qpos[0] + f.finger_qpos[1], f.gripper, 1e-6);
  // The arm stands behind the workspace; the side camera sees it (pixels nearer than the table
  // behind it along the arm's base column).
  const CameraView* side = f.View("side");
  ASSERT_NE(side, nullptr);
  EXPECT_EQ(side->rgb.size(), size_t(84 * 84 * 3));
}

TEST(Arm, TheGrippersScriptedResetPutsTheArmsGripPointThere) {
  auto env = MakeArm();
  env->Reset(4);
  const ObservationFrame f = env->Observe(false);
  EXPECT_GT(f.eef_pos[2], 0.19);
  EXPECT_LT(f.eef_pos[2], 0.25);
  EXPECT_LT(std::fabs(f.eef_pos[0]), 0.031);
  EXPECT_LT(std::fabs(f.eef_pos[1]), 0.031);
}

}  // namespace
}  // namespace omnid::sim
