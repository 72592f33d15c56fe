// TabletopEnv: one MuJoCo tabletop task with a Cartesian two-finger gripper, reset from a seed,
// stepped at 10 Hz with absolute position targets, observed through cameras and proprioception.
#pragma once

#include <mujoco/mujoco.h>

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "omnid/sim/action_source.h"
#include "omnid/sim/arm.h"
#include "omnid/sim/observation.h"
#include "omnid/sim/renderer.h"
#include "omnid/sim/task.h"

namespace omnid::sim {

struct EnvConfig {
  TaskKind task = TaskKind::kLift;
  Variant variant = Variant::kNominal;
  int image_width = 84;
  int image_height = 84;
  std::vector<std::string> cameras = {"front", "side", "wrist"};
  /// The cameras whose sensor the dead_depth / dead_rgb variants kill.
  std::vector<std::string> dead_cameras = {"front"};
  /// Render each view's semantic mask of the task objects (CameraView::mask) beside its images.
  bool masks = false;
  /// Cameras rendered at another (square) size than image_width x image_height: a policy with a
  /// dual-resolution expert asks for its camera at twice the size, the others keep theirs.
  std::map<std::string, int> camera_sizes;
  /// Domain randomization for demonstrations (demos --randomize appearance): every episode draws
  /// the table and floor material and colour, the lights and each task object's colour from
  /// their own seed stream, on top of the variant. The layout and every other stream are those of
  /// the same seed without it.
  bool randomize_appearance = false;
  /// The robot (both take the same action; the arm's frames carry its joint state too).
  Robot robot = Robot::kGripper;
  /// Camera `name`'s image size, width then height.
  std::pair<int, int> CameraSize(const std::string& name) const {
    const auto it = camera_sizes.find(name);
    return it == camera_sizes.end() ? std::pair<int, int>{image_width, image_height}
                                    : std::pair<int, int>{it->second, it->second};
  }
};

/// The scene options of a configuration (its largest image, the randomization's textures).
SceneOptions SceneFor(const EnvConfig& config);

/// Thread contract: an environment is used from one thread; its renderer is created lazily on
/// the first Observe(true) and is bound to that thread.
class TabletopEnv {
 public:
  static std::unique_ptr<TabletopEnv> Create(const EnvConfig& config, std::string* error);
  ~TabletopEnv();
  TabletopEnv(const TabletopEnv&) = delete;
  TabletopEnv& operator=(const TabletopEnv&) = delete;

  /// Places objects and draws the variant's parameters from `seed`; the same seed gives the same
  /// state bit for bit.
  void Reset(std::uint64_t seed);
  /// Applies one action for one control step (kSubsteps physics steps).
  void Step(const Action& action);
  /// The frame at the current state. Rendering is skipped when with_images is false; `cameras`
  /// (when not empty) renders only those of the configured cameras. Each camera's sensor noise
  /// has its own stream, so a camera's images do not depend on which others are rendered.
  /// Fails (throws std::runtime_error) only when rendering was asked and no GL context exists.
  ObservationFrame Observe(bool with_images, const std::vector<std::string>& cameras = {});
  /// Advances the sensor-noise streams of `cameras` (all when empty) exactly as rendering them
  /// in Observe would, without rendering: a caller that skips the images of a frame nobody reads
  /// keeps every later image identical to a run that rendered every frame.
  void SkipImages(const std::vector<std::string>& cameras = {});

  bool Success() const;
  /// Whether the state shows the task's first stage (SubgoalName): lift "grasp", both fingers
  /// touch the cube; stack "pick", the red cube is held (a finger touches it) with its bottom at
  /// least 2 cm above the table; push "contact", a finger touches the cube.
  bool SubgoalReached() const;
  int step_count() const { return step_; }
  int max_steps() const { return MaxSteps(config_.task); }
  const EnvConfig& config() const { return config_; }

  /// Flattened simulator state (time, qpos, qvel), robomimic's "states".
  std::vector<double> State() const;

  // For tests and hand-made scenes: set a free object's pose (zero velocity), the gripper's grip
  // point and opening, then call Forward().
  void SetObjectPose(const std::string& object, const std::array<double, 3>& pos,
                     const std::array<double, 4>& quat = {1, 0, 0, 0});
  void SetGripper(const std::array<double, 3>& pos, double opening);
  void Forward();
  /// Runs physics with the current controls for `seconds` (settling hand-made scenes).
  void Settle(double seconds);

  const mjModel* model() const { return model_; }
  /// The arm's controller (null for the floating gripper).
  const ArmController* arm() const { return arm_.get(); }
  mjData* data() { return data_; }
  /// Push task: the target region's centre (x, y) in this episode.
  std::array<double, 2> push_target() const { return push_target_; }

 private:
  explicit TabletopEnv(const EnvConfig& config) : config_(config) {}
  void CaptureNominal();
  void ApplyVariant(std::mt19937_64& rng);
  void RandomizeAppearance(std::mt19937_64& rng);
  void PlaceObjects(std::mt19937_64& rng);
  void ApplyDepthNoise(CameraView* view, std::mt19937_64& rng);
  /// The mask_noise variant: per object, drop its pixels, shift them, or erode them. Draws the
  /// same number of values from `rng` whatever the mask holds (so SkipImages can match it).
  void ApplyMaskNoise(CameraView* view, std::mt19937_64& rng) const;
  /// Whether configured camera `c` is among `cameras` (all are when it is empty).
  bool Selected(const std::vector<std::string>& cameras, size_t c) const;
  /// The renderer of one image size, created on first use (bound to the calling thread).
  OffscreenRenderer& RendererFor(std::pair<int, int> size);
  bool InContact(int geom_a_body, int geom_b_body) const;
  std::array<double, 3> BodyPos(int body) const;

  EnvConfig config_;
  mjModel* model_ = nullptr;
  mjData* data_ = nullptr;
  mjModel* nominal_ = nullptr;  // untouched copy; variants start from it at every reset
  std::map<std::pair<int, int>, std::unique_ptr<OffscreenRenderer>> renderers_;  // per image size
  int step_ = 0;
  std::uint64_t seed_ = 0;
  std::vector<std::mt19937_64> noise_rng_;  // per configured camera
  std::vector<std::mt19937_64> mask_rng_;   // per configured camera (mask_noise)
  std::vector<std::uint8_t> body_labels_;   // per body: 0, or 1 + its index in TaskObjects
  std::array<double, 2> push_target_{};

  std::unique_ptr<ArmController> arm_;  // --robot arm
  std::array<double, 3> arm_target_{};  // the grip point the arm's controller tracks

  // ids resolved once
  int jnt_gx_ = -1, jnt_fl_ = -1, jnt_fr_ = -1;
  int act_x_ = -1, act_fl_ = -1, act_fr_ = -1;
  int site_grip_ = -1;
  int body_finger_l_ = -1, body_finger_r_ = -1;
  std::vector<int> object_bodies_;  // TaskObjects order
  std::vector<int> distractor_bodies_;
  std::vector<int> camera_ids_;
  int body_table_ = -1;
  int target_geom_ = -1;
};

}  // namespace omnid::sim
