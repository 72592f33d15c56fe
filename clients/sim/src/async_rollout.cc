// The asynchronous episode (docs/realtime.md): physics does not wait for the server. A request
// carries the observation of step t; its chunk (actions[i] meant for step t + i) can drive from
// step t + D on, D charged by the latency model; meanwhile the robot executes what it has. The
// strategy decides the switch. The server's answer is computed when the request is sent (it only
// reads that observation), and held until its arrival step, so fixed latency is deterministic.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <optional>

#include "omnid/sim/rollout.h"

namespace omnid::sim {
namespace {

struct DatedChunk {
  int origin = 0;  // actions[i] is for step origin + i
  std::vector<Action> actions;
  bool covers(int step) const {
    return step >= origin && step < origin + static_cast<int>(actions.size());
  }
};

struct InFlight {
  int observed = 0, arrival = 0;
  ActionChunk chunk;
};

class AsyncEpisode {
 public:
  AsyncEpisode(TabletopEnv& env, ActionSource& source, const RolloutOptions& o,
               EpisodeResult* result)
      : env_(env), source_(source), o_(o), result_(result) {}

  // Called at step t before its action: takes in an arrived chunk, sends a request if due.
  // Returns whether the action of step t comes from a chunk that arrived now and replaced another
  // (the first chunk of an episode replaces the held start, which is not a chunk switch).
  enum class Change { kNone, kFirst, kSwitch };
  Change Update(int t, const std::deque<ObservationFrame>& history) {
    const bool had_chunk = started_;
    bool switched = false;
    if (flight_ && t >= flight_->arrival) switched = Arrive(t);
    if (!flight_ && Due(t)) switched = Send(t, history) || switched;
    return !switched ? Change::kNone : had_chunk ? Change::kSwitch : Change::kFirst;
  }

  // The action for step t, or nullopt when no chunk covers it.
  std::optional<Action> ActionAt(int t) const {
    if (o_.async != AsyncStrategy::kEnsemble) {
      if (!plan_.covers(t)) return std::nullopt;
      return plan_.actions[size_t(t - plan_.origin)];
    }
    double wsum = 0;
    std::array<double, kActionDim> acc{};
    int i = 0;
    for (const DatedChunk& c : ensemble_) {  // oldest first: weight exp(-k i)
      if (!c.covers(t)) continue;
      const double w = std::exp(-k_ * i++);
      const Action& a = c.actions[size_t(t - c.origin)];
      for (int j = 0; j < kActionDim; ++j) acc[size_t(j)] += w * a[size_t(j)];
      wsum += w;
    }
    if (wsum == 0) return std::nullopt;
    Action a{};
    for (int j = 0; j < kActionDim; ++j) a[size_t(j)] = float(acc[size_t(j)] / wsum);
    return a;
  }

  // The step of the next request, when it can be told now (for rendering only what it reads).
  std::optional<int> NextAsk(int t) const {
    if (o_.chunk_size_threshold > 0) return std::nullopt;
    const bool ensemble = o_.async == AsyncStrategy::kEnsemble;
    if (flight_)
      return ensemble ? flight_->arrival : std::max(flight_->arrival, flight_->observed + every_);
    if (!started_ || ensemble) return t;
    return std::max(t, origin_ + every_);
  }

 private:
  bool Due(int t) const {
    if (!started_ || o_.async == AsyncStrategy::kEnsemble) return true;
    if (o_.chunk_size_threshold > 0) {
      const int left = plan_.origin + static_cast<int>(plan_.actions.size()) - t;
      return double(left) <= o_.chunk_size_threshold * double(horizon_);
    }
    return t - origin_ >= every_;
  }

  bool Send(int t, const std::deque<ObservationFrame>& history) {
    RealTimeRequest rq = o_.real_time;
    rq.method = ServerSide(o_.async) ? std::string(AsyncStrategyName(o_.async)) : "";
    rq.delay = declared_;
    rq.executed = started_ ? t - origin_ : 0;
    for (int k = t; started_ && plan_.covers(k); ++k)
      rq.prefix.push_back(plan_.actions[size_t(k - plan_.origin)]);
    const std::vector<ObservationFrame> frames(history.begin(), history.end());
    const auto t0 = std::chrono::steady_clock::now();
    ActionChunk chunk = source_.next_real_time(frames, rq);
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (chunk.actions.empty()) throw ActionSourceError("action source returned an empty chunk");
    int d = o_.latency.steps;
    if (o_.latency.kind == LatencyKind::kMeasured) {
      d = std::max(1, int(std::ceil(ms * o_.latency.scale / (1000.0 * kControlDt) - 1e-9)));
      declared_ = d;  // the next request declares the delay this one had
    }
    result_->latency_ms.push_back(ms);
    result_->latency_steps.push_back(d);
    for (const auto& [name, w] : chunk.weights) result_->weight_sum[name] += w;
    flight_ = InFlight{t, t + d, std::move(chunk)};
    return d == 0 && Arrive(t);
  }

  // The chunk in flight takes over at step t (the strategy's switch).
  bool Arrive(int t) {
    DatedChunk fresh{flight_->observed, std::move(flight_->chunk.actions)};
    const int n_steps = o_.n_action_steps > 0 ? o_.n_action_steps : flight_->chunk.n_action_steps;
    flight_.reset();
    horizon_ = static_cast<int>(fresh.actions.size());
    every_ = std::clamp(n_steps > 0 ? n_steps : horizon_, 1, horizon_);
    origin_ = fresh.origin;
    started_ = true;
    ++result_->switches;
    if (o_.async == AsyncStrategy::kEnsemble) {
      ensemble_.push_back(std::move(fresh));
      while (!ensemble_.empty() &&
             ensemble_.front().origin + static_cast<int>(ensemble_.front().actions.size()) <= t)
        ensemble_.pop_front();
      return true;
    }
    const double w_old = OldChunkWeight(o_.async);
    if (w_old > 0) {  // LeRobot's aggregation where the old and new chunks overlap
      for (int k = std::max(t, fresh.origin); fresh.covers(k) && plan_.covers(k); ++k) {
        Action& a = fresh.actions[size_t(k - fresh.origin)];
        const Action& old = plan_.actions[size_t(k - plan_.origin)];
        for (int j = 0; j < kActionDim; ++j)
          a[size_t(j)] = float(w_old * old[size_t(j)] + (1 - w_old) * a[size_t(j)]);
      }
    }
    plan_ = std::move(fresh);
    return true;
  }

  TabletopEnv& env_;
  ActionSource& source_;
  const RolloutOptions& o_;
  EpisodeResult* result_;
  DatedChunk plan_;
  std::deque<DatedChunk> ensemble_;
  std::optional<InFlight> flight_;
  bool started_ = false;
  int origin_ = 0, every_ = 1, horizon_ = 1;
  int declared_ = o_.latency.kind == LatencyKind::kFixed ? o_.latency.steps : 1;
  double k_ = o_.temporal_ensemble_k >= 0 ? o_.temporal_ensemble_k : 0.01;
};

double GripPointStep(const Action& a, const Action& b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

}  // namespace

EpisodeResult RunAsyncEpisode(TabletopEnv& env, ActionSource& source, const RolloutOptions& options,
                              int index, std::uint64_t seed, EpisodeObserver* observer) {
  EpisodeResult result;
  result.index = index;
  result.seed = seed;
  const SourceNeeds needs = source.needs();
  const bool observer_images = observer && observer->WantsImages(index);
  const bool images = needs.images || observer_images;
  const std::vector<std::string> cameras =
      observer_images ? std::vector<std::string>{} : needs.cameras;
  const int n_obs = std::max(1, options.n_obs_steps);
  try {
    env.Reset(seed);
    source.reset(EpisodeInfo{std::string(TaskName(env.config().task)),
                             std::string(VariantName(env.config().variant)), index, seed,
                             env.max_steps()});
    if (observer) observer->OnBegin(index, env);
    std::deque<ObservationFrame> history(size_t(n_obs), env.Observe(images, cameras));
    AsyncEpisode episode(env, source, options, &result);
    const ObservationFrame& first = history.back();
    Action last{first.eef_pos[0], first.eef_pos[1], first.eef_pos[2], -1.0f};  // hold, open
    bool success = false, subgoal = false;
    while (env.step_count() < env.max_steps() && !success) {
      const int t = env.step_count();
      const AsyncEpisode::Change change = episode.Update(t, history);
      const std::optional<Action> planned = episode.ActionAt(t);
      const Action action = planned ? *planned : last;
      if (!planned) ++result.starved_steps;
      // The first chunk takes over from the held start (no chunk before it): its jump is neither a
      // switch between chunks nor a step within one.
      if (t > 0 && change != AsyncEpisode::Change::kFirst) {
        double& jerk =
            change == AsyncEpisode::Change::kSwitch ? result.boundary_jerk : result.within_jerk;
        jerk = std::max(jerk, GripPointStep(action, last));
      }
      last = action;
      if (observer) observer->OnStep(index, history.back(), action, env);
      env.Step(action);
      success = env.Success();
      subgoal = subgoal || success || env.SubgoalReached();
      history.pop_front();
      // Render the new frame only if the next request can read it (or it cannot be told).
      const std::optional<int> ask = episode.NextAsk(t + 1);
      const bool read = observer_images || !ask || *ask - (t + 1) < n_obs;
      history.push_back(env.Observe(images && read, cameras));
      if (images && !read) env.SkipImages(cameras);
    }
    result.success = success;
    result.subgoal = subgoal;
    result.length = env.step_count();
  } catch (const std::exception& e) {
    result.error = e.what();
    result.success = false;
    result.length = env.step_count();
  }
  if (observer) observer->OnEnd(index, result);
  return result;
}

}  // namespace omnid::sim
