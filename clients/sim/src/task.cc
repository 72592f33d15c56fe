#include "omnid/sim/task.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "omnid/sim/arm.h"

namespace omnid::sim {
namespace {

constexpr std::array<std::pair<TaskKind, std::string_view>, 3> kTasks = {{
    {TaskKind::kLift, "lift"},
    {TaskKind::kStack, "stack"},
    {TaskKind::kPush, "push"},
}};

constexpr std::array<std::pair<Variant, std::string_view>, 10> kVariants = {{
    {Variant::kNominal, "nominal"},
    {Variant::kBackground, "background"},
    {Variant::kLighting, "lighting"},
    {Variant::kCameraShift, "camera_shift"},
    {Variant::kDistractors, "distractors"},
    {Variant::kObjectColor, "object_color"},
    {Variant::kDepthNoise, "depth_noise"},
    {Variant::kDeadDepth, "dead_depth"},
    {Variant::kDeadRgb, "dead_rgb"},
    {Variant::kMaskNoise, "mask_noise"},
}};

using Vec3 = std::array<double, 3>;

Vec3 Sub(const Vec3& a, const Vec3& b) {
  return {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
}
Vec3 Cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
Vec3 Normalized(const Vec3& a) {
  const double n = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
  return {a[0] / n, a[1] / n, a[2] / n};
}

// MJCF camera orientation (xyaxes) for a camera at `pos` looking at `target` with world z up.
// MuJoCo cameras look along their -z axis with +y up in the image.
std::string LookAtXyAxes(const Vec3& pos, const Vec3& target) {
  const Vec3 forward = Normalized(Sub(target, pos));
  const Vec3 right = Normalized(Cross(forward, {0, 0, 1}));
  const Vec3 back = {-forward[0], -forward[1], -forward[2]};
  const Vec3 up = Cross(back, right);
  char buf[160];
  std::snprintf(buf, sizeof(buf), "%.6f %.6f %.6f %.6f %.6f %.6f", right[0], right[1], right[2],
                up[0], up[1], up[2]);
  return buf;
}

std::string Camera(const std::string& name, const Vec3& pos, const Vec3& target, double fovy) {
  char buf[320];
  std::snprintf(buf, sizeof(buf),
                R"(<camera name="%s" pos="%.4f %.4f %.4f" xyaxes="%s" fovy="%.1f"/>)", name.c_str(),
                pos[0], pos[1], pos[2], LookAtXyAxes(pos, target).c_str(), fovy);
  return buf;
}

std::string Cube(const std::string& name, const char* rgba, double half = kCubeHalf) {
  std::ostringstream s;
  s << "<body name=\"" << name << "\" pos=\"0 0 " << half << "\">"
    << "<freejoint name=\"" << name << "\"/>"
    << "<geom name=\"" << name << "\" class=\"cube\" rgba=\"" << rgba << "\"";
  if (half != kCubeHalf) s << " size=\"" << half << " " << half << " " << half << "\"";
  s << "/></body>\n";
  return s.str();
}

// The floating Cartesian gripper: three slides, the hand and its fingers.
std::string GripperMjcf(const std::string& wrist_camera) {
  std::ostringstream x;
  x << R"(  <body name="gripper" pos="0 0 0">
    <joint name="gx" type="slide" axis="1 0 0" range="-0.3 0.3" damping="60"/>
    <joint name="gy" type="slide" axis="0 1 0" range="-0.3 0.3" damping="60"/>
    <joint name="gz" type="slide" axis="0 0 1" range="0 0.45" damping="60"/>
    <site name="grip" pos="0 0 0" size="0.004" rgba="1 0 0 0"/>
    <geom name="palm" type="box" pos="0 0 0.055" size="0.02 0.055 0.01" mass="0.3" material="metal"/>
    <geom name="mast" type="cylinder" pos="0 0 0.4" size="0.012 0.34" mass="0.01" contype="0" conaffinity="0" material="metal"/>
    )"
    << wrist_camera << R"(
    <body name="finger_left">
      <joint name="fl" type="slide" axis="0 1 0" range="0 )"
    << kFingerTravel << R"(" damping="8"/>
      <geom name="finger_left" class="finger" pos="0 0.005 0.02"/>
    </body>
    <body name="finger_right">
      <joint name="fr" type="slide" axis="0 -1 0" range="0 )"
    << kFingerTravel << R"(" damping="8"/>
      <geom name="finger_right" class="finger" pos="0 -0.005 0.02"/>
    </body>
  </body>
)";
  return x.str();
}

}  // namespace

std::optional<Robot> ParseRobot(std::string_view name) {
  if (name == "gripper") return Robot::kGripper;
  if (name == "arm") return Robot::kArm;
  return std::nullopt;
}

std::string_view RobotName(Robot robot) {
  return robot == Robot::kArm ? "arm" : "gripper";
}

std::optional<TaskKind> ParseTask(std::string_view name) {
  for (const auto& [kind, n] : kTasks)
    if (n == name) return kind;
  return std::nullopt;
}

std::string_view TaskName(TaskKind task) {
  for (const auto& [kind, n] : kTasks)
    if (kind == task) return n;
  return "?";
}

std::optional<Variant> ParseVariant(std::string_view name) {
  for (const auto& [v, n] : kVariants)
    if (n == name) return v;
  return std::nullopt;
}

std::string_view VariantName(Variant variant) {
  for (const auto& [v, n] : kVariants)
    if (v == variant) return n;
  return "?";
}

std::vector<Variant> AllVariants() {
  std::vector<Variant> out;
  for (const auto& [v, n] : kVariants) out.push_back(v);
  return out;
}

int MaxSteps(TaskKind task) {
  switch (task) {
    case TaskKind::kLift: return 150;
    case TaskKind::kStack: return 300;
    case TaskKind::kPush: return 200;
  }
  return 200;
}

std::string_view SubgoalName(TaskKind task) {
  switch (task) {
    case TaskKind::kLift: return "grasp";
    case TaskKind::kStack: return "pick";
    case TaskKind::kPush: return "contact";
  }
  return "contact";
}

std::vector<std::string> TaskObjects(TaskKind task) {
  if (task == TaskKind::kStack) return {"cube_red", "cube_blue"};
  return {"cube"};
}

namespace {

// The background variant's alternatives the environment chooses between at every reset.
void BackgroundAssets(std::ostringstream& x) {
  x << R"(  <texture name="table_tex0" type="2d" builtin="checker" rgb1="0.9 0.9 0.9" rgb2="0.2 0.2 0.2" width="256" height="256"/>
  <texture name="table_tex1" type="2d" builtin="flat" mark="random" random="0.25" rgb1="0.45 0.3 0.2" markrgb="0.8 0.7 0.5" width="256" height="256"/>
  <texture name="table_tex2" type="2d" builtin="gradient" rgb1="0.2 0.5 0.3" rgb2="0.8 0.9 0.7" width="256" height="256"/>
  <texture name="table_tex3" type="2d" builtin="flat" mark="cross" rgb1="0.3 0.35 0.6" markrgb="0.9 0.9 0.3" width="256" height="256"/>
  <texture name="floor_tex0" type="2d" builtin="checker" rgb1="0.8 0.3 0.2" rgb2="0.2 0.1 0.1" width="256" height="256"/>
  <texture name="floor_tex1" type="2d" builtin="flat" mark="random" random="0.4" rgb1="0.1 0.3 0.1" markrgb="0.6 0.9 0.6" width="256" height="256"/>
  <texture name="floor_tex2" type="2d" builtin="gradient" rgb1="0.9 0.8 0.6" rgb2="0.2 0.2 0.4" width="256" height="256"/>
  <texture name="floor_tex3" type="2d" builtin="checker" rgb1="0.95 0.95 0.95" rgb2="0.6 0.6 0.65" width="256" height="256"/>
  <material name="table_alt0" texture="table_tex0" texrepeat="8 8"/>
  <material name="table_alt1" texture="table_tex1" texrepeat="2 2"/>
  <material name="table_alt2" texture="table_tex2" texrepeat="1 1"/>
  <material name="table_alt3" texture="table_tex3" texrepeat="4 4"/>
  <material name="floor_alt0" texture="floor_tex0" texrepeat="10 10"/>
  <material name="floor_alt1" texture="floor_tex1" texrepeat="3 3"/>
  <material name="floor_alt2" texture="floor_tex2" texrepeat="1 1"/>
  <material name="floor_alt3" texture="floor_tex3" texrepeat="12 12"/>
)";
}

// Appearance randomization's own textures (none of them is a background-variant texture).
void AppearanceAssets(std::ostringstream& x) {
  x << R"(  <texture name="table_rtex0" type="2d" builtin="checker" rgb1="0.75 0.7 0.55" rgb2="0.5 0.42 0.3" width="256" height="256"/>
  <texture name="table_rtex1" type="2d" builtin="flat" mark="edge" rgb1="0.55 0.55 0.6" markrgb="0.2 0.2 0.25" width="256" height="256"/>
  <texture name="table_rtex2" type="2d" builtin="gradient" rgb1="0.7 0.4 0.35" rgb2="0.3 0.25 0.5" width="256" height="256"/>
  <texture name="table_rtex3" type="2d" builtin="flat" mark="random" random="0.15" rgb1="0.35 0.45 0.35" markrgb="0.9 0.9 0.85" width="256" height="256"/>
  <texture name="floor_rtex0" type="2d" builtin="checker" rgb1="0.3 0.3 0.5" rgb2="0.6 0.6 0.8" width="256" height="256"/>
  <texture name="floor_rtex1" type="2d" builtin="flat" mark="cross" rgb1="0.5 0.4 0.3" markrgb="0.2 0.15 0.1" width="256" height="256"/>
  <texture name="floor_rtex2" type="2d" builtin="gradient" rgb1="0.2 0.4 0.45" rgb2="0.85 0.75 0.7" width="256" height="256"/>
  <texture name="floor_rtex3" type="2d" builtin="flat" mark="random" random="0.3" rgb1="0.6 0.55 0.5" markrgb="0.25 0.3 0.2" width="256" height="256"/>
  <material name="table_rand0" texture="table_rtex0" texrepeat="6 6"/>
  <material name="table_rand1" texture="table_rtex1" texrepeat="3 3"/>
  <material name="table_rand2" texture="table_rtex2" texrepeat="1 1"/>
  <material name="table_rand3" texture="table_rtex3" texrepeat="2 2"/>
  <material name="floor_rand0" texture="floor_rtex0" texrepeat="8 8"/>
  <material name="floor_rand1" texture="floor_rtex1" texrepeat="4 4"/>
  <material name="floor_rand2" texture="floor_rtex2" texrepeat="1 1"/>
  <material name="floor_rand3" texture="floor_rtex3" texrepeat="6 6"/>
)";
}

// The end of the assets, the defaults, lights, floor, walls, table and fixed cameras.
void SceneMjcf(std::ostringstream& x) {
  x << R"(</asset>
<default>
  <default class="cube">
    <geom type="box" size=")"
    << kCubeHalf << " " << kCubeHalf << " " << kCubeHalf
    << R"(" mass="0.08" friction="1.2 0.005 0.0001" condim="4"/>
  </default>
  <default class="arm">
    <joint axis="0 0 1" armature="0.1" damping="1" limited="true"/>
    <geom contype="2" conaffinity="1" rgba="0.9 0.9 0.88 1" friction="1 0.005 0.0001"/>
  </default>
  <default class="finger">
    <geom type="box" size="0.012 0.005 0.025" pos="0 0 0.02" mass="0.05" friction="2 0.005 0.0001" condim="4" material="finger"/>
  </default>
</default>
<worldbody>
  <light name="key" pos="0.5 -0.4 1.6" dir="-0.3 0.25 -1" diffuse="0.6 0.6 0.6" specular="0.2 0.2 0.2" castshadow="true" cutoff="70" exponent="1"/>
  <light name="fill" pos="-0.6 0.6 1.3" dir="0.4 -0.4 -1" diffuse="0.25 0.25 0.25" specular="0 0 0" castshadow="false"/>
  <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor"/>
  <geom name="wall_back" type="box" pos="-1.1 0 0.25" size="0.02 1.6 1.0" material="wall"/>
  <geom name="wall_left" type="box" pos="0 1.1 0.25" size="1.6 0.02 1.0" material="wall"/>
  <body name="table" pos="0 0 -0.375">
    <geom name="table" type="box" size="0.45 0.6 0.375" material="table"/>
  </body>
  )" << Camera("front", {0.72, 0.0, 0.52}, {0.0, 0.0, 0.06}, 45)
    << "\n  " << Camera("side", {0.05, -0.72, 0.52}, {0.0, 0.0, 0.06}, 45) << R"(
)";
}

// The robot, the task's objects, the push target and the distractors.
void BodiesMjcf(std::ostringstream& x, TaskKind task, Variant variant, const SceneOptions& scene) {
  const std::string wrist = Camera("wrist", {0.05, 0.0, 0.085}, {-0.005, 0.0, -0.03}, 65);
  x << (scene.robot == Robot::kArm ? ArmBodiesMjcf(wrist) : GripperMjcf(wrist));
  if (task == TaskKind::kStack) {
    x << Cube("cube_red", "0.85 0.12 0.12 1") << Cube("cube_blue", "0.12 0.28 0.88 1", kBaseHalf);
  } else {
    x << Cube("cube", "0.85 0.12 0.12 1");
  }
  if (task == TaskKind::kPush) {
    x << R"(  <body name="target" mocap="true" pos="0 0 0.0005">
    <geom name="target" type="cylinder" size=")"
      << kPushTargetRadius << R"( 0.0005" rgba="0.15 0.7 0.25 1" contype="0" conaffinity="0"/>
  </body>
)";
  }
  if (variant == Variant::kDistractors) {
    x << R"(  <body name="distractor0" pos="0.3 0.3 0.02"><freejoint/><geom type="sphere" size="0.02" mass="0.05" rgba="0.9 0.8 0.1 1"/></body>
  <body name="distractor1" pos="0.3 0.35 0.02"><freejoint/><geom type="cylinder" size="0.018 0.02" mass="0.05" rgba="0.1 0.7 0.7 1"/></body>
  <body name="distractor2" pos="0.3 0.4 0.02"><freejoint/><geom type="box" size="0.016 0.016 0.016" mass="0.05" rgba="0.6 0.2 0.7 1"/></body>
  <body name="distractor3" pos="0.3 0.45 0.02"><freejoint/><geom type="capsule" size="0.014 0.025" euler="0 1.5708 0" mass="0.05" rgba="0.95 0.5 0.1 1"/></body>
)";
  }
}

// The end of the world, the finger contact exclusion and the actuators.
void ActuatorsMjcf(std::ostringstream& x, const SceneOptions& scene) {
  x << R"(</worldbody>
<contact>
  <exclude body1="finger_left" body2="finger_right"/>
</contact>
<actuator>
)";
  if (scene.robot == Robot::kArm) {
    x << ArmActuatorsMjcf();
  } else {
    x << R"(  <position name="ax" joint="gx" kp="2000" ctrlrange="-0.3 0.3" forcerange="-80 80"/>
  <position name="ay" joint="gy" kp="2000" ctrlrange="-0.3 0.3" forcerange="-80 80"/>
  <position name="az" joint="gz" kp="2000" ctrlrange="0 0.45" forcerange="-80 80"/>
)";
  }
  x << R"(  <position name="afl" joint="fl" kp="300" ctrlrange="0 )" << kFingerTravel
    << R"(" forcerange="-12 12"/>
  <position name="afr" joint="fr" kp="300" ctrlrange="0 )"
    << kFingerTravel << R"(" forcerange="-12 12"/>
</actuator>
</mujoco>
)";
}

}  // namespace

std::string BuildMjcf(TaskKind task, Variant variant, const SceneOptions& scene) {
  const int off = std::max(640, scene.image_size_hint);
  std::ostringstream x;
  x << "<mujoco model=\"omnid_" << TaskName(task) << "_" << VariantName(variant) << "\">\n";
  x << R"(<compiler angle="radian" autolimits="true"/>
<option timestep=")"
    << kTimestep << R"(" cone="elliptic" impratio="10"/>
<statistic extent="1" center="0 0 0.1"/>
<visual>
  <global offwidth=")"
    << off << "\" offheight=\"" << off << R"("/>
  <quality offsamples="0" shadowsize="2048"/>
  <map znear="0.01" zfar="5"/>
  <headlight ambient="0.25 0.25 0.25" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
</visual>
<asset>
  <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.42 0.44 0.46" rgb2="0.36 0.38 0.40" width="256" height="256"/>
  <material name="floor" texture="floor_tex" texrepeat="6 6" reflectance="0"/>
  <material name="wall" rgba="0.78 0.78 0.74 1"/>
  <material name="table" rgba="0.62 0.52 0.40 1" specular="0.1"/>
  <material name="metal" rgba="0.55 0.57 0.6 1" specular="0.5" shininess="0.5"/>
  <material name="finger" rgba="0.25 0.25 0.28 1"/>
)";
  if (variant == Variant::kBackground) BackgroundAssets(x);
  if (scene.appearance_textures) AppearanceAssets(x);
  SceneMjcf(x);
  BodiesMjcf(x, task, variant, scene);
  ActuatorsMjcf(x, scene);
  return x.str();
}

}  // namespace omnid::sim
