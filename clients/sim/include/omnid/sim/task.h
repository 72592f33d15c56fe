// The tabletop tasks: names, episode caps and how each one's MJCF is put together.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace omnid::sim {

enum class TaskKind { kLift, kStack, kPush };

/// The robot: the floating Cartesian gripper (three slides and two fingers) or the 7-joint arm
/// with the same hand (omnid/sim/arm.h). Both take the same 4-float absolute action.
enum class Robot { kGripper, kArm };
std::optional<Robot> ParseRobot(std::string_view name);
std::string_view RobotName(Robot robot);

/// Appearance and sensor shifts. Each one draws its parameters per episode from the reset seed;
/// the object layout for a given seed is the same in every variant.
enum class Variant {
  kNominal,
  kBackground,   ///< table and floor colour and texture.
  kLighting,     ///< light direction, colour and intensity.
  kCameraShift,  ///< fixed cameras moved 1-3 cm and 1.5-4 degrees, the wrist camera less.
  kDistractors,  ///< extra loose objects on the table.
  kObjectColor,  ///< cube colours shifted in hue and brightness.
  kDepthNoise,   ///< depth noise growing with distance, dropped pixels (depth 0) at edges and at
                 ///< random.
  kDeadDepth,    ///< the front camera's depth sensor dead: every pixel invalid (0).
  kDeadRgb,      ///< the front camera's RGB sensor dead: every pixel black.
  kMaskNoise,    ///< semantic masks fail as a detector's do: per frame and object, dropped,
                 ///< shifted by a few pixels or eroded (images and depth are nominal).
};

std::optional<TaskKind> ParseTask(std::string_view name);
std::string_view TaskName(TaskKind task);
std::optional<Variant> ParseVariant(std::string_view name);
std::string_view VariantName(Variant variant);
std::vector<Variant> AllVariants();

/// Control runs at 10 Hz; each control step is kSubsteps physics steps of kTimestep seconds.
inline constexpr double kTimestep = 0.002;
inline constexpr int kSubsteps = 50;
inline constexpr double kControlDt = kTimestep * kSubsteps;

/// Episode cap, in control steps.
int MaxSteps(TaskKind task);
/// The name of the task's first stage, which omnid-sim reports beside success as partial credit
/// (TabletopEnv::SubgoalReached): lift "grasp", stack "pick", push "contact".
std::string_view SubgoalName(TaskKind task);

/// The task objects whose poses are privileged state ("cube" for lift and push; "cube_red" and
/// "cube_blue" for stack).
std::vector<std::string> TaskObjects(TaskKind task);

/// Number of loose distractor objects in the distractors variant.
inline constexpr int kNumDistractors = 4;

/// What the scene holds besides the task and variant.
struct SceneOptions {
  int image_size_hint = 84;  ///< the largest camera image, for the offscreen buffer
  /// The table and floor textures of appearance randomization (demos --randomize appearance):
  /// other textures than the background variant's, so that variant stays unseen in training.
  bool appearance_textures = false;
  Robot robot = Robot::kGripper;
};

/// The complete MJCF document of a task in a variant. The model is self-contained (no files).
std::string BuildMjcf(TaskKind task, Variant variant, const SceneOptions& scene = {});

/// Cube half-size in metres; cubes are 5 cm.
inline constexpr double kCubeHalf = 0.025;
/// Half-size of stack's blue base block: 7 cm, larger and taller than the red cube, so that shape
/// alone (a colourless point cloud) tells the block to pick from the block to stack it on.
inline constexpr double kBaseHalf = 0.035;
/// Finger travel per finger (m); the opening between fingers is 0 .. 2 * kFingerTravel.
inline constexpr double kFingerTravel = 0.04;
/// Push task: the cube succeeds when its centre is within this radius of the target centre.
inline constexpr double kPushTargetRadius = 0.03;

}  // namespace omnid::sim
