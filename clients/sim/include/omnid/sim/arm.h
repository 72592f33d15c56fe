// The 7-joint arm of `--robot arm` (docs/sim.md, "The arm"): the Franka Emika Panda's published
// kinematics (modified DH parameters, joint and velocity limits) with geometry of the project's own
// (capsules and boxes), the floating gripper's two-finger hand on its flange, and a Cartesian
// controller that turns the 4-float absolute action every policy speaks (grip-point x, y, z,
// gripper) into joint targets: damped least-squares IK of the grip point with the hand pointing
// down, null-space posture control, rate limits from the joint velocity limits, joint PD servos
// with gravity compensation.
#pragma once

#include <mujoco/mujoco.h>

#include <array>
#include <memory>
#include <string>

namespace omnid::sim {

/// Franka's modified DH parameters (Craig): frame i = frame i-1 . RotX(alpha[i]) . TransX(a[i]) .
/// RotZ(q_i) . TransZ(d[i]) for joints i = 0..6; index 7 is the flange (q = 0).
struct PandaKinematics {
  static constexpr std::array<double, 8> a = {0, 0, 0, 0.0825, -0.0825, 0, 0.088, 0};
  static constexpr std::array<double, 8> d = {0.333, 0, 0.316, 0, 0.384, 0, 0, 0.107};
  static constexpr double kHalfPi = 1.5707963267948966;
  static constexpr std::array<double, 8> alpha = {0,        -kHalfPi, kHalfPi, kHalfPi,
                                                  -kHalfPi, kHalfPi,  kHalfPi, 0};
  static constexpr std::array<double, 7> q_min = {-2.8973, -1.7628, -2.8973, -3.0718,
                                                  -2.8973, -0.0175, -2.8973};
  static constexpr std::array<double, 7> q_max = {2.8973, 1.7628, 2.8973, -0.0698,
                                                  2.8973, 3.7525, 2.8973};
  static constexpr std::array<double, 7> v_max = {2.1750, 2.1750, 2.1750, 2.1750,
                                                  2.6100, 2.6100, 2.6100};
  /// The grip point (between the fingertips) lies this far from the flange along its z axis.
  static constexpr double kFlangeToGrip = 0.1034;
};

/// Where the arm's base stands (on a pedestal at the table's back edge, table height) and its rest
/// posture (the null-space target; hand down above the workspace).
inline constexpr std::array<double, 3> kArmBase = {-0.56, 0.0, 0.0};
inline constexpr std::array<double, 7> kArmRest = {0.0, -0.25, 0.0, -2.15, 0.0, 1.9, 0.785398};

/// The world-from-flange transform (4x4 row-major) at joint angles q, from the DH parameters
/// alone (no MuJoCo): for tests and for checking the model.
std::array<double, 16> PandaFlangePose(const std::array<double, 7>& q);

/// MJCF of the arm: the bodies (inside <worldbody>) and its actuators (inside <actuator>).
std::string ArmBodiesMjcf(const std::string& wrist_camera);
std::string ArmActuatorsMjcf();

/// The Cartesian controller of one environment's arm.
class ArmController {
 public:
  static std::unique_ptr<ArmController> Create(const mjModel* m, std::string* error);
  ~ArmController();
  ArmController(const ArmController&) = delete;
  ArmController& operator=(const ArmController&) = delete;

  /// Joint angles that put the grip point at `target` with the hand down, starting from `q`
  /// (damped least squares, null-space pull to kArmRest, within the joint limits). Returns the
  /// position error left (m).
  double Solve(const std::array<double, 3>& target, std::array<double, 7>* q) const;
  /// One control step's joint targets towards `target`: the IK solution from the current state,
  /// each joint's move limited to its velocity limit over `dt`.
  void Command(const mjData* d, const std::array<double, 3>& target, double dt,
               std::array<double, 7>* q_target) const;
  /// The joint servos' targets.
  void Drive(mjData* d, const std::array<double, 7>& q) const;
  /// Puts the arm at `q` at rest (qpos, qvel 0, servo targets).
  void Place(mjData* d, const std::array<double, 7>& q) const;
  /// Before each physics step: gravity (and Coriolis) compensation of the arm's joints.
  void Compensate(mjData* d) const;
  std::array<double, 7> Joints(const mjData* d) const;
  std::array<double, 7> Velocities(const mjData* d) const;
  int site() const { return site_; }

 private:
  ArmController() = default;
  const mjModel* m_ = nullptr;
  mjData* scratch_ = nullptr;  // kinematics for the IK iterations
  std::array<int, 7> qpos_{}, dof_{}, act_{};
  int site_ = -1;
};

}  // namespace omnid::sim
