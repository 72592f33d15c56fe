#include "omnid/sim/rollout.h"

#include <atomic>
#include <chrono>
#include <cmath>
#include <deque>
#include <future>
#include <mutex>
#include <stdexcept>
#include <thread>

#include "omnid/sim/progress.h"
#include "omnid/sim/stats.h"

namespace omnid::sim {
namespace {

struct TimedChunk {
  ActionChunk chunk;
  double latency_ms = 0;
};

TimedChunk Ask(ActionSource& source, const std::deque<ObservationFrame>& history) {
  const std::vector<ObservationFrame> frames(history.begin(), history.end());
  const auto t0 = std::chrono::steady_clock::now();
  TimedChunk out;
  out.chunk = source.next(frames);
  out.latency_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  if (out.chunk.actions.empty()) throw ActionSourceError("action source returned an empty chunk");
  return out;
}

void Record(const TimedChunk& c, EpisodeResult* result) {
  result->latency_ms.push_back(c.latency_ms);
  for (const auto& [name, w] : c.chunk.weights) result->weight_sum[name] += w;
}

int ExecutableSteps(const RolloutOptions& options, const ActionChunk& chunk) {
  const int size = static_cast<int>(chunk.actions.size());
  if (options.n_action_steps > 0) return std::min(options.n_action_steps, size);
  if (chunk.n_action_steps > 0) return std::min(chunk.n_action_steps, size);
  return size;
}

struct Dated {
  int start;
  std::vector<Action> actions;
};

// ACT's temporal ensembling: the chunks that cover `step`, oldest first, weighted exp(-k i).
Action EnsembleAction(std::deque<Dated>* ensemble, int step, double k) {
  while (!ensemble->empty() &&
         ensemble->front().start + static_cast<int>(ensemble->front().actions.size()) <= step)
    ensemble->pop_front();
  double wsum = 0;
  std::array<double, kActionDim> acc{};
  int i = 0;
  for (const Dated& d : *ensemble) {
    const double w = std::exp(-k * i++);
    const Action& a = d.actions[step - d.start];
    for (int j = 0; j < kActionDim; ++j) acc[j] += w * a[j];
    wsum += w;
  }
  Action action{};
  for (int j = 0; j < kActionDim; ++j) action[j] = static_cast<float>(acc[j] / wsum);
  return action;
}

// The actions to execute once the plan ran out: the pending early request's chunk (without the
// `skip` actions for steps taken since its observation), else a fresh request's.
std::vector<Action> Replan(ActionSource& source, const std::deque<ObservationFrame>& history,
                           const RolloutOptions& options, int skip,
                           std::future<TimedChunk>* pending, EpisodeResult* result) {
  std::vector<Action> plan;
  if (pending->valid()) {
    TimedChunk c = pending->get();
    Record(c, result);
    const int n = ExecutableSteps(options, c.chunk);
    const int end = std::min(static_cast<int>(c.chunk.actions.size()), skip + n);
    for (int k = skip; k < end; ++k) plan.push_back(c.chunk.actions[k]);
  }
  if (plan.empty()) {
    TimedChunk c = Ask(source, history);
    Record(c, result);
    const int n = ExecutableSteps(options, c.chunk);
    plan.assign(c.chunk.actions.begin(), c.chunk.actions.begin() + n);
  }
  return plan;
}

// One chunk at a time: the actions of the chunk in hand, and (with early_request) the next
// chunk asked for on a helper thread when few are left.
class ChunkPlanner {
 public:
  Action Next(ActionSource& source, const std::deque<ObservationFrame>& history,
              const RolloutOptions& options, int step, EpisodeResult* result) {
    if (pos_ >= plan_.size()) {
      pos_ = 0;
      plan_ = Replan(source, history, options, step - pending_step_, &pending_, result);
    }
    const Action action = plan_[pos_++];
    if (options.early_request > 0 && !pending_.valid() && left() > 0 &&
        left() <= options.early_request) {
      pending_step_ = step;
      pending_ = std::async(std::launch::async, [&source, h = history] { return Ask(source, h); });
    }
    return action;
  }
  int left() const { return static_cast<int>(plan_.size() - pos_); }
  void Wait() {
    if (pending_.valid()) pending_.wait();
  }

 private:
  std::vector<Action> plan_;  // actions still to execute, pos_ onwards
  size_t pos_ = 0;
  std::future<TimedChunk> pending_;
  int pending_step_ = -1;  // step whose observation the pending early request used
};

// What an episode renders: images at all, from which cameras ({} = all), and lazily.
struct ImagePlan {
  bool images;
  std::vector<std::string> cameras;
  bool lazy;
};

ImagePlan PlanImages(const SourceNeeds& needs, bool observer_images,
                     const RolloutOptions& options) {
  ImagePlan p;
  p.images = needs.images || observer_images;
  // Only the cameras the source reads, unless an observer (video, frame grid) wants them all.
  p.cameras = observer_images ? std::vector<std::string>{} : needs.cameras;
  // Rendering dominates an episode's cost. When the next request's step is known (one chunk at
  // a time: no early request, no temporal ensembling, no observer wanting every frame), only
  // the n_obs frames that request reads are rendered; the others skip their images but advance
  // the sensor noise as rendering would, so the episode is the same as one rendering them all.
  p.lazy = needs.images && !observer_images && options.temporal_ensemble_k < 0 &&
           options.early_request <= 0;
  return p;
}

// Resets the environment and the source for episode `index`.
void BeginEpisode(TabletopEnv& env, ActionSource& source, int index, std::uint64_t seed,
                  EpisodeObserver* observer) {
  env.Reset(seed);
  EpisodeInfo info;
  info.task = std::string(TaskName(env.config().task));
  info.variant = std::string(VariantName(env.config().variant));
  info.episode_index = index;
  info.seed = seed;
  info.max_steps = env.max_steps();
  source.reset(info);
  if (observer) observer->OnBegin(index, env);
}

}  // namespace

EpisodeResult RunEpisode(TabletopEnv& env, ActionSource& source, const RolloutOptions& options,
                         int index, std::uint64_t seed, EpisodeObserver* observer) {
  if (options.latency.asynchronous())
    return RunAsyncEpisode(env, source, options, index, seed, observer);
  EpisodeResult result;
  result.index = index;
  result.seed = seed;
  const ImagePlan ip =
      PlanImages(source.needs(), observer && observer->WantsImages(index), options);
  const bool images = ip.images, lazy_images = ip.lazy;
  const std::vector<std::string>& cameras = ip.cameras;
  const int n_obs = std::max(1, options.n_obs_steps);
  ChunkPlanner planner;
  try {
    BeginEpisode(env, source, index, seed, observer);

    std::deque<ObservationFrame> history(n_obs, env.Observe(images, cameras));
    std::deque<Dated> ensemble;

    bool success = false, subgoal = false;
    while (env.step_count() < env.max_steps() && !success) {
      const int step = env.step_count();
      Action action{};
      if (options.temporal_ensemble_k >= 0) {
        TimedChunk c = Ask(source, history);
        Record(c, &result);
        ensemble.push_back({step, std::move(c.chunk.actions)});
        action = EnsembleAction(&ensemble, step, options.temporal_ensemble_k);
      } else {
        action = planner.Next(source, history, options, step, &result);
      }
      if (observer) observer->OnStep(index, history.back(), action, env);
      env.Step(action);
      success = env.Success();
      subgoal = subgoal || success || env.SubgoalReached();
      history.pop_front();
      // The next request comes once the `left` planned actions are taken: it reads this frame
      // only if it is among its last n_obs.
      const bool read = !lazy_images || planner.left() < n_obs;
      history.push_back(env.Observe(images && read, cameras));
      if (images && !read) env.SkipImages(cameras);
      // A frame the next request reads, but not as its newest: the source may send it ahead.
      if (lazy_images && read && planner.left() > 0)
        source.observe_ahead(history.back(), history.back().step + planner.left());
    }
    result.success = success;
    result.subgoal = subgoal;
    result.length = env.step_count();
  } catch (const std::exception& e) {
    result.error = e.what();
    result.success = false;
    result.length = env.step_count();
  }
  planner.Wait();
  if (observer) observer->OnEnd(index, result);
  return result;
}

// The summary of the episodes that ran (done[i]), in episode order.
static RolloutSummary Summarize(std::vector<EpisodeResult>& results,
                                const std::vector<char>& done) {
  RolloutSummary s;
  std::vector<double> latencies;
  double length_sum = 0;
  for (size_t i = 0; i < results.size(); ++i) {
    if (!done[i]) continue;
    EpisodeResult& r = results[i];
    s.successes += r.success ? 1 : 0;
    s.subgoals += r.subgoal ? 1 : 0;
    s.failed_with_error += r.error.empty() ? 0 : 1;
    length_sum += r.length;
    latencies.insert(latencies.end(), r.latency_ms.begin(), r.latency_ms.end());
    for (const auto& [name, w] : r.weight_sum) s.mean_weights[name] += w;
    s.episodes.push_back(std::move(r));
  }
  const int n = static_cast<int>(s.episodes.size());
  s.success_rate = n ? static_cast<double>(s.successes) / n : 0.0;
  std::tie(s.wilson_low, s.wilson_high) = WilsonInterval(s.successes, n);
  std::tie(s.subgoal_wilson_low, s.subgoal_wilson_high) = WilsonInterval(s.subgoals, n);
  s.mean_length = n ? length_sum / n : 0.0;
  s.requests = static_cast<int>(latencies.size());
  for (auto& [name, w] : s.mean_weights) w /= std::max(1, s.requests);
  std::vector<double> steps;
  for (const EpisodeResult& r : s.episodes) {
    s.mean_boundary_jerk += r.boundary_jerk / std::max(1, n);
    s.mean_within_jerk += r.within_jerk / std::max(1, n);
    s.mean_starved_steps += double(r.starved_steps) / std::max(1, n);
    steps.insert(steps.end(), r.latency_steps.begin(), r.latency_steps.end());
  }
  for (double d : steps) s.mean_latency_steps += d / double(steps.size());
  s.latency_p50_ms = Percentile(latencies, 50);
  s.latency_p95_ms = Percentile(latencies, 95);
  s.latency_p99_ms = Percentile(latencies, 99);
  return s;
}

RolloutSummary RunRollouts(const EnvConfig& env_config, const ActionSourceFactory& make_source,
                           const RolloutOptions& options, EpisodeObserver* observer) {
  const int workers = std::max(1, std::min(options.parallel, options.episodes));
  std::vector<EpisodeResult> results(options.episodes);
  std::vector<char> done(options.episodes, 0);
  std::atomic<int> next{0};
  std::atomic<int> successes{0};
  std::mutex mutex;
  std::string setup_error;
  ProgressBar bar("episodes", options.episodes, options.progress);

  auto work = [&](int worker) {
    std::string error;
    std::unique_ptr<TabletopEnv> env = TabletopEnv::Create(env_config, &error);
    std::unique_ptr<ActionSource> source = env ? make_source(worker) : nullptr;
    if (!env || !source) {
      std::lock_guard<std::mutex> lock(mutex);
      setup_error = env ? "could not create the action source" : error;
      return;
    }
    while (true) {
      if (options.stop_after_successes > 0 && successes.load() >= options.stop_after_successes)
        break;
      const int i = next.fetch_add(1);
      if (i >= options.episodes) break;
      EpisodeResult r = RunEpisode(*env, *source, options, i, options.seed + i, observer);
      if (r.success) successes.fetch_add(1);
      {
        std::lock_guard<std::mutex> lock(mutex);
        results[i] = std::move(r);
        done[i] = 1;
      }
      bar.Tick("ok " + std::to_string(successes.load()));
    }
  };
  std::vector<std::thread> threads;
  for (int w = 1; w < workers; ++w) threads.emplace_back(work, w);
  work(0);
  for (auto& t : threads) t.join();
  bar.Finish();
  if (!setup_error.empty()) throw std::runtime_error(setup_error);

  return Summarize(results, done);
}

}  // namespace omnid::sim
