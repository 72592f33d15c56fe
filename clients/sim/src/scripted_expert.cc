#include "omnid/sim/scripted_expert.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "omnid/sim/seeding.h"

namespace omnid::sim {
namespace {

using Vec3 = std::array<double, 3>;

Vec3 PosOf(const ObservationFrame& f, const char* name) {
  const ObjectPose* p = f.Object(name);
  if (!p) throw ActionSourceError(std::string("scripted expert needs privileged pose of ") + name);
  return p->pos;
}

Vec3 Eef(const ObservationFrame& f) {
  return {f.eef_pos[0], f.eef_pos[1], f.eef_pos[2]};
}

double Dist(const Vec3& a, const Vec3& b) {
  return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}

// Distance the pusher's centre keeps behind the cube centre along the push direction.
constexpr double kPushStandoff = kCubeHalf + 0.013;

}  // namespace

ScriptedExpert::ScriptedExpert(TaskKind task, ExpertOptions options)
    : task_(task), options_(options) {}

void ScriptedExpert::reset(const EpisodeInfo& episode) {
  rng_.seed(SeedFor(episode.seed, SeedStream::kExpert));
  phase_ = Phase::kStart;
  started_ = false;
  t_ = steps_ = 0;
  gripper_ = -1;
  retries_ = 0;
  wait_steps_ = 0;
  hover_z_ = Draw(0.09, 0.13);
  carry_z_ = Draw(0.13, 0.17);
}

int ScriptedExpert::Steps(int lo, int hi) {
  if (!options_.randomize) return (lo + hi) / 2;
  return std::uniform_int_distribution<int>(lo, hi)(rng_);
}

double ScriptedExpert::Draw(double lo, double hi) {
  if (!options_.randomize) return 0.5 * (lo + hi);
  return std::uniform_real_distribution<double>(lo, hi)(rng_);
}

void ScriptedExpert::Segment(const Vec3& goal, int steps) {
  from_ = target_;
  goal_ = goal;
  // At most ~2.5 cm per control step, so the position controller keeps up.
  const int needed = static_cast<int>(std::ceil(Dist(from_, goal_) / 0.025));
  steps_ = std::max({steps, needed, 1});
  t_ = 0;
}

const char* ScriptedExpert::phase_name() const {
  switch (phase_) {
    case Phase::kStart: return "start";
    case Phase::kApproach: return "approach";
    case Phase::kDescend: return "descend";
    case Phase::kClose: return "close";
    case Phase::kLift: return "lift";
    case Phase::kCarry: return "carry";
    case Phase::kLower: return "lower";
    case Phase::kOpen: return "open";
    case Phase::kRetreat: return "retreat";
    case Phase::kWait: return "wait";
    case Phase::kRise: return "rise";
    case Phase::kPushApproach: return "push_approach";
    case Phase::kPushDescend: return "push_descend";
    case Phase::kPush: return "push";
    case Phase::kDone: return "done";
  }
  return "?";
}

void ScriptedExpert::Begin(Phase phase, const ObservationFrame& f) {
  phase_ = phase;
  const char* grasped = task_ == TaskKind::kStack ? "cube_red" : "cube";
  switch (phase) {
    case Phase::kApproach: {
      const Vec3 c = PosOf(f, grasped);
      gripper_ = -1;
      Segment({c[0], c[1], hover_z_}, Steps(8, 14));
      break;
    }
    case Phase::kDescend: {
      const Vec3 c = PosOf(f, grasped);
      Segment({c[0], c[1], std::max(0.012, c[2] - 0.005 + Draw(-0.003, 0.003))}, Steps(6, 10));
      break;
    }
    case Phase::kClose:
      gripper_ = 1;
      Segment(target_, Steps(4, 7));
      break;
    case Phase::kLift:
      Segment({target_[0], target_[1], task_ == TaskKind::kStack ? carry_z_ : Draw(0.14, 0.2)},
              Steps(7, 12));
      break;
    case Phase::kCarry: {
      const Vec3 red = PosOf(f, "cube_red"), blue = PosOf(f, "cube_blue"), e = Eef(f);
      Segment({blue[0] + e[0] - red[0], blue[1] + e[1] - red[1], carry_z_}, Steps(10, 16));
      break;
    }
    case Phase::kLower: {
      const Vec3 red = PosOf(f, "cube_red"), blue = PosOf(f, "cube_blue"), e = Eef(f);
      const double red_goal_z = blue[2] + kBaseHalf + kCubeHalf + Draw(0.004, 0.009);
      Segment({blue[0] + e[0] - red[0], blue[1] + e[1] - red[1], red_goal_z + e[2] - red[2]},
              Steps(8, 12));
      break;
    }
    default: BeginLater(phase, f); break;
  }
}

void ScriptedExpert::BeginLater(Phase phase, const ObservationFrame& f) {
  switch (phase) {
    case Phase::kOpen:
      gripper_ = -1;
      Segment(target_, Steps(4, 6));
      break;
    case Phase::kRetreat:
      Segment({target_[0], target_[1], target_[2] + Draw(0.05, 0.08)}, Steps(5, 8));
      break;
    case Phase::kWait:
      wait_steps_ = 0;
      Segment(target_, 1);
      break;
    case Phase::kRise:
      gripper_ = -1;
      Segment({target_[0], target_[1], std::max(target_[2], hover_z_)}, Steps(4, 6));
      break;
    case Phase::kPushApproach: {
      const Vec3 c = PosOf(f, "cube"), g = PosOf(f, "target");
      const double dx = g[0] - c[0], dy = g[1] - c[1], n = std::hypot(dx, dy) + 1e-9;
      gripper_ = 1;
      Segment({c[0] - kPushStandoff * 1.6 * dx / n, c[1] - kPushStandoff * 1.6 * dy / n, hover_z_},
              Steps(8, 14));
      break;
    }
    case Phase::kPushDescend:
      Segment({target_[0], target_[1], Draw(0.015, 0.02)}, Steps(5, 8));
      break;
    case Phase::kPush:
    case Phase::kStart:
    case Phase::kDone: Segment(target_, 1); break;
    default: break;  // Begin's
  }
}

void ScriptedExpert::Transition(const ObservationFrame& f) {
  const char* grasped = task_ == TaskKind::kStack ? "cube_red" : "cube";
  switch (phase_) {
    case Phase::kApproach: Begin(Phase::kDescend, f); break;
    case Phase::kDescend: Begin(Phase::kClose, f); break;
    case Phase::kClose: Begin(Phase::kLift, f); break;
    case Phase::kLift: {
      const bool holding = PosOf(f, grasped)[2] > kCubeHalf + 0.03 && f.gripper > 0.03;
      if (!holding) {
        ++retries_;
        Begin(Phase::kOpen, f);
      } else {
        Begin(task_ == TaskKind::kStack ? Phase::kCarry : Phase::kWait, f);
      }
      break;
    }
    case Phase::kCarry: Begin(Phase::kLower, f); break;
    case Phase::kLower: Begin(Phase::kOpen, f); break;
    case Phase::kOpen:
      Begin(task_ == TaskKind::kStack && PosOf(f, grasped)[2] > 2 * kCubeHalf ? Phase::kRetreat
                                                                              : Phase::kRise,
            f);
      break;
    case Phase::kRetreat: Begin(Phase::kWait, f); break;
    case Phase::kRise:
      Begin(task_ == TaskKind::kPush ? Phase::kPushApproach : Phase::kApproach, f);
      break;
    case Phase::kWait:
      // Success ends the episode before we get here; waiting long means it failed: retry.
      if (++wait_steps_ > 8) {
        ++retries_;
        Begin(Phase::kRise, f);
      } else {
        t_ = 0;
      }
      break;
    case Phase::kPushApproach: Begin(Phase::kPushDescend, f); break;
    case Phase::kPushDescend: Begin(Phase::kPush, f); break;
    case Phase::kPush: PushStep(f); break;
    case Phase::kStart:
    case Phase::kDone: t_ = 0; break;
  }
}

void ScriptedExpert::PushStep(const ObservationFrame& f) {
  const Vec3 c = PosOf(f, "cube"), g = PosOf(f, "target"), e = Eef(f);
  const double dx = g[0] - c[0], dy = g[1] - c[1], n = std::hypot(dx, dy) + 1e-9;
  const double ux = dx / n, uy = dy / n;
  const double lateral = std::fabs((e[0] - c[0]) * -uy + (e[1] - c[1]) * ux);
  const double behind = (c[0] - e[0]) * ux + (c[1] - e[1]) * uy;
  if (n < 0.008) {
    Begin(Phase::kRetreat, f);
  } else if (lateral > 0.02 || behind < kCubeHalf) {
    ++retries_;
    Begin(Phase::kRise, f);
  } else {
    const double advance = std::min(0.012, n);
    Segment({c[0] - kPushStandoff * ux + advance * ux, c[1] - kPushStandoff * uy + advance * uy,
             target_[2]},
            1);
  }
}

ActionChunk ScriptedExpert::next(std::span<const ObservationFrame> history) {
  if (history.empty()) throw ActionSourceError("scripted expert: empty observation history");
  const ObservationFrame& f = history.back();
  if (!started_) {
    started_ = true;
    target_ = Eef(f);
    Begin(task_ == TaskKind::kPush ? Phase::kPushApproach : Phase::kApproach, f);
  }
  // Advance through finished phases (a phase may decide to restart the grasp).
  for (int guard = 0; guard < 4 && PhaseDone(); ++guard) Transition(f);
  ++t_;
  const double s = std::clamp(static_cast<double>(t_) / steps_, 0.0, 1.0);
  const double w = s * s * (3 - 2 * s);  // smoothstep
  for (int c = 0; c < 3; ++c) target_[c] = from_[c] + w * (goal_[c] - from_[c]);
  std::normal_distribution<double> noise(0.0, options_.action_noise);
  ActionChunk chunk;
  Action a;
  for (int c = 0; c < 3; ++c)
    a[c] = static_cast<float>(target_[c] + (options_.action_noise > 0 ? noise(rng_) : 0.0));
  a[3] = static_cast<float>(gripper_);
  chunk.actions.push_back(a);
  chunk.n_action_steps = 1;
  chunk.dt = kControlDt;
  return chunk;
}

}  // namespace omnid::sim
