// The closed-loop rollout: environments stepped with actions from an ActionSource, with
// observation history, chunk execution, temporal ensembling and early chunk requests, K at once.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "omnid/sim/action_source.h"
#include "omnid/sim/async.h"
#include "omnid/sim/env.h"

namespace omnid::sim {

struct RolloutOptions {
  int episodes = 10;
  std::uint64_t seed = 0;  ///< episode i resets from seed + i
  int parallel = 1;        ///< environments (threads) at once
  int n_obs_steps = 1;     ///< frames of history given to the source
  /// Actions executed from each chunk before asking again; 0 = the chunk's own n_action_steps
  /// (all of it when that is 0 too).
  int n_action_steps = 0;
  /// ACT-style temporal ensembling: ask every step and average all chunks' predictions for the
  /// step with weights exp(-k * i), i = 0 for the oldest. Negative = off.
  double temporal_ensemble_k = -1;
  /// Ask for the next chunk (on a helper thread) when this many actions of the current one are
  /// left; the new chunk's actions for steps already taken are skipped. 0 = off.
  int early_request = 0;
  /// Asynchronous execution (docs/realtime.md): with a latency model other than stop-the-world,
  /// the robot keeps executing while a request is in flight, and `async` decides the switch.
  LatencyModel latency;
  AsyncStrategy async = AsyncStrategy::kNaive;
  /// LeRobot's chunk_size_threshold: ask when the actions left / chunk size <= this. 0 = ask once
  /// n_action_steps have passed since the executing chunk's observation (RTC's schedule).
  double chunk_size_threshold = 0;
  /// For server-side strategies: the soft mask, guidance ceiling and candidates sent along.
  RealTimeRequest real_time;
  /// Stop starting new episodes once this many have succeeded (0 = run all `episodes`).
  int stop_after_successes = 0;
  bool progress = true;  ///< text progress bar on stderr
};

struct EpisodeResult {
  int index = 0;
  std::uint64_t seed = 0;
  bool success = false;
  bool subgoal = false;            ///< the task's first stage was reached (or it succeeded)
  int length = 0;                  ///< control steps taken
  std::string error;               ///< set when the source or renderer failed
  std::vector<double> latency_ms;  ///< one entry per ActionSource::next call
  /// Asynchronous rollouts: the control steps each request's latency charged, the largest change
  /// of the commanded grip point (m) across a chunk switch and within a chunk, and the steps the
  /// robot held its last action because no chunk covered them.
  std::vector<int> latency_steps;
  double boundary_jerk = 0, within_jerk = 0;
  int switches = 0, starved_steps = 0;
  /// Per expert, the applied weights summed over the episode's chunks (latency_ms.size() of them).
  std::map<std::string, double> weight_sum;
};

/// Sees every step of the episodes it asks for. Called from worker threads, possibly
/// concurrently for different episodes: implementations synchronize themselves.
class EpisodeObserver {
 public:
  virtual ~EpisodeObserver() = default;
  /// Whether this episode's frames should carry images (rendering costs ~ms per camera).
  virtual bool WantsImages(int episode) const = 0;
  /// Before the episode's first step.
  virtual void OnBegin(int episode, const TabletopEnv& env) {}
  /// The frame observed before `action` was applied, and (for recording) the simulator state.
  virtual void OnStep(int episode, const ObservationFrame& frame, const Action& action,
                      const TabletopEnv& env) = 0;
  virtual void OnEnd(int episode, const EpisodeResult& result) = 0;
};

struct RolloutSummary {
  std::vector<EpisodeResult> episodes;  ///< in index order
  int successes = 0;
  double success_rate = 0, wilson_low = 0, wilson_high = 0;
  int subgoals = 0;  ///< episodes that reached the task's first stage (SubgoalName)
  double subgoal_wilson_low = 0, subgoal_wilson_high = 0;
  double mean_length = 0;
  double latency_p50_ms = 0, latency_p95_ms = 0, latency_p99_ms = 0;
  int requests = 0;
  int failed_with_error = 0;
  /// Asynchronous rollouts: means over episodes of the per-episode largest jerks, the mean
  /// latency charged in steps, and held steps per episode.
  double mean_boundary_jerk = 0, mean_within_jerk = 0, mean_latency_steps = 0,
         mean_starved_steps = 0;
  std::map<std::string, double> mean_weights;  ///< per expert, over every chunk of every episode
};

/// Runs the episodes; throws std::runtime_error when an environment cannot be created.
RolloutSummary RunRollouts(const EnvConfig& env_config, const ActionSourceFactory& make_source,
                           const RolloutOptions& options, EpisodeObserver* observer = nullptr);

/// One episode with asynchronous execution (options.latency is not stop-the-world).
EpisodeResult RunAsyncEpisode(TabletopEnv& env, ActionSource& source, const RolloutOptions& options,
                              int index, std::uint64_t seed, EpisodeObserver* observer);

/// Runs one episode in an existing environment (the loop body of RunRollouts).
EpisodeResult RunEpisode(TabletopEnv& env, ActionSource& source, const RolloutOptions& options,
                         int index, std::uint64_t seed, EpisodeObserver* observer);

}  // namespace omnid::sim
