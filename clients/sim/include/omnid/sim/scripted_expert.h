// ScriptedExpert: the oracle. Waypoints computed from privileged object poses, with randomized
// timing, heights and small action noise so that demonstrations are diverse; it re-plans (retries
// a grasp, re-aims a push) when the state says a phase failed.
#pragma once

#include <array>
#include <random>

#include "omnid/sim/action_source.h"
#include "omnid/sim/task.h"

namespace omnid::sim {

struct ExpertOptions {
  double action_noise = 0.002;  ///< std of Gaussian noise on the xyz targets, metres.
  bool randomize = true;        ///< randomize durations and heights (false: fixed mid values).
};

class ScriptedExpert final : public ActionSource {
 public:
  explicit ScriptedExpert(TaskKind task, ExpertOptions options = {});
  SourceNeeds needs() const override {
    return {.images = false, .privileged_state = true, .cameras = {}};
  }
  void reset(const EpisodeInfo& episode) override;
  /// Returns a one-action chunk for the newest frame (uses frame.objects and eef_pos only).
  ActionChunk next(std::span<const ObservationFrame> history) override;

  /// Name of the current phase, for debugging and tests.
  const char* phase_name() const;

 private:
  enum class Phase {
    kStart,
    kApproach,
    kDescend,
    kClose,
    kLift,
    kCarry,
    kLower,
    kOpen,
    kRetreat,
    kWait,
    kRise,
    kPushApproach,
    kPushDescend,
    kPush,
    kDone
  };
  using Vec3 = std::array<double, 3>;
  void Begin(Phase phase, const ObservationFrame& frame);
  // Begin's phases after the grasp is lifted: open, retreat, wait, rise and the push's.
  void BeginLater(Phase phase, const ObservationFrame& frame);
  // The next phase once the current one is done (a phase may restart the grasp).
  void Transition(const ObservationFrame& frame);
  // One step of the closed-loop push: behind the cube on the cube-target line, advancing.
  void PushStep(const ObservationFrame& frame);
  void Segment(const Vec3& goal, int steps);
  int Steps(int lo, int hi);
  double Draw(double lo, double hi);
  bool PhaseDone() const { return t_ >= steps_; }

  TaskKind task_;
  ExpertOptions options_;
  std::mt19937_64 rng_;
  Phase phase_ = Phase::kStart;
  Vec3 target_{};  // last commanded xyz (noise-free)
  Vec3 from_{}, goal_{};
  int t_ = 0, steps_ = 0;
  double gripper_ = -1;
  double hover_z_ = 0.11, carry_z_ = 0.15;
  int retries_ = 0, wait_steps_ = 0;
  bool started_ = false;
};

}  // namespace omnid::sim
