// What one control step of the simulator shows a policy: camera views with their geometry,
// proprioception, and (privileged, for oracles and datasets only) the object poses.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace omnid::sim {

/// Pinhole intrinsics in pixels. Pixel (u, v) = (column, row) has its centre at integer coordinates
/// (OpenCV convention), so for a centred principal point cx = (width - 1) / 2.
struct CameraIntrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  int width = 0, height = 0;
};

/// One camera at one instant. Images are row-major, row 0 at the top.
struct CameraView {
  std::string name;
  CameraIntrinsics intrinsics;
  /// 4x4 row-major world-from-camera transform, OpenCV camera axes: x right, y down, z forward.
  std::array<double, 16> world_from_camera{};
  std::vector<std::uint8_t> rgb;  ///< height x width x 3, uint8.
  std::vector<float> depth;  ///< height x width, metres along the optical axis (z); 0 = no reading.
  /// height x width semantic labels: 0 background, i + 1 where task object i (TaskObjects order)
  /// is drawn. Empty unless the environment renders masks (EnvConfig::masks).
  std::vector<std::uint8_t> mask;
};

/// Pose of a task object in world coordinates; quaternion is (w, x, y, z) as in MuJoCo.
struct ObjectPose {
  std::string name;
  std::array<double, 3> pos{};
  std::array<double, 4> quat{1, 0, 0, 0};
};

/// Everything observed at one control step, taken before that step's action is applied.
struct ObservationFrame {
  int step = 0;                     ///< control step index within the episode.
  double time = 0;                  ///< simulated seconds since reset.
  std::vector<CameraView> views;    ///< empty when the episode runs without rendering.
  std::array<float, 3> eef_pos{};   ///< grip point (between the fingertips), world metres.
  float gripper = 0;                ///< finger opening, metres (0 closed .. 0.08 open).
  std::vector<ObjectPose> objects;  ///< privileged state; never sent to a policy server.
  /// The arm's state (empty for the floating gripper), under robosuite's names in the demos:
  /// robot0_joint_pos, robot0_joint_vel, robot0_eef_quat (w, x, y, z), robot0_gripper_qpos.
  std::vector<float> joint_pos, joint_vel;
  std::array<float, 4> eef_quat{1, 0, 0, 0};
  std::array<float, 2> finger_qpos{};

  /// The proprio vector a policy sees: eef_pos (3) then gripper (1).
  std::array<float, 4> Proprio() const { return {eef_pos[0], eef_pos[1], eef_pos[2], gripper}; }
  const CameraView* View(const std::string& camera) const {
    for (const auto& v : views)
      if (v.name == camera) return &v;
    return nullptr;
  }
  const ObjectPose* Object(const std::string& object) const {
    for (const auto& o : objects)
      if (o.name == object) return &o;
    return nullptr;
  }
};

}  // namespace omnid::sim
