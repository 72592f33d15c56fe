// ActionSource: whatever decides the robot's next actions in a rollout. The scripted oracle is one;
// a gRPC client of omnid-server is another. The rollout loop only talks to this interface.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "omnid/sim/observation.h"

namespace omnid::sim {

/// One action: absolute target (x, y, z) of the grip point in world metres, then the gripper
/// command in [-1, 1] (-1 open, +1 closed).
using Action = std::array<float, 4>;
inline constexpr int kActionDim = 4;

/// A chunk of future actions; actions[0] is meant for the step of the newest observation given.
struct ActionChunk {
  std::vector<Action> actions;
  /// How many of the actions the source suggests executing before asking again; 0 = caller decides.
  int n_action_steps = 0;
  /// Seconds between actions (0.1 at the simulator's 10 Hz); 0 = unknown.
  double dt = 0;
  /// The expert weights the server applied to this chunk (empty for sources without experts).
  std::map<std::string, double> weights;
};

/// What a source is told when an episode starts.
struct EpisodeInfo {
  std::string task;       ///< "lift", "stack", "push".
  std::string variant;    ///< "nominal", ...
  int episode_index = 0;  ///< index within the run.
  std::uint64_t seed =
      0;  ///< the episode's reset seed; sources derive their own randomness from it.
  int max_steps = 0;
};

/// What a source needs in each ObservationFrame; lets the loop skip rendering for oracles.
struct SourceNeeds {
  bool images = true;
  bool privileged_state = false;
  std::vector<std::string> cameras;  ///< with images: only these cameras (empty: every camera)
};

/// What an asynchronous rollout adds to a request (docs/realtime.md): the actions that will
/// execute before the new chunk can take over, so a server-side strategy can condition on them.
struct RealTimeRequest {
  std::string method;          ///< "inpaint", "rtc", "bid"; empty: a plain chunk
  int delay = 0;               ///< D: steps that surely run before the new chunk drives
  int executed = 0;            ///< steps since the observation of the chunk executing now
  std::vector<Action> prefix;  ///< the actions planned for the new chunk's steps 0.. (robot units)
  std::string schedule;        ///< soft mask: "exp", "linear", "hard" (empty: the server's)
  double beta_max = 0;         ///< rtc guidance ceiling (0: the server's)
  int candidates = 0;          ///< bid: candidate chunks (0: the policy's)
};

/// Contract: one instance serves one environment at a time and is called from one thread at a
/// time (the rollout loop creates one per worker with ActionSourceFactory). next() may block (a
/// network round trip); it may be called from a helper thread when the loop requests early, but
/// never concurrently with itself. Errors are reported by throwing ActionSourceError; the loop
/// records the episode as failed with that message.
class ActionSource {
 public:
  virtual ~ActionSource() = default;
  virtual SourceNeeds needs() const = 0;
  /// Called before the first next() of each episode.
  virtual void reset(const EpisodeInfo& episode) = 0;
  /// history: the last n_obs_steps frames, oldest first, newest last (padded at the start of an
  /// episode by repeating the first frame). Returns at least one action.
  virtual ActionChunk next(std::span<const ObservationFrame> history) = 0;
  /// The same, for an asynchronous rollout: sources that can condition on the prefix (the
  /// server) do; the others ignore it.
  virtual ActionChunk next_real_time(std::span<const ObservationFrame> history,
                                     const RealTimeRequest& real_time) {
    (void)real_time;
    return next(history);
  }
  /// A frame the next next() will read, not as its newest, given as soon as it is observed
  /// (one chunk at a time), with the step of that next() call's newest frame; the server source
  /// may send it ahead. The default ignores it.
  virtual void observe_ahead(const ObservationFrame& frame, int request_step) {
    (void)frame;
    (void)request_step;
  }
};

struct ActionSourceError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// Creates the source for one rollout worker (worker index 0..parallel-1).
using ActionSourceFactory = std::function<std::unique_ptr<ActionSource>(int worker)>;

}  // namespace omnid::sim
