#include "omnid/sim/rollout.h"

#include <gtest/gtest.h>

#include <mutex>

#include "omnid/sim/scripted_expert.h"
#include "scene_fixtures.h"

namespace omnid::sim {
namespace {

// A fake policy: every chunk encodes the step of the observation it answered and the index
// within the chunk, so the test can tell which chunk each executed action came from.
class StepEchoSource final : public ActionSource {
 public:
  explicit StepEchoSource(int horizon) : horizon_(horizon) {}
  SourceNeeds needs() const override {
    return {.images = false, .privileged_state = false, .cameras = {}};
  }
  void reset(const EpisodeInfo&) override {}
  ActionChunk next(std::span<const ObservationFrame> history) override {
    std::lock_guard<std::mutex> lock(mutex_);
    history_sizes.push_back(static_cast<int>(history.size()));
    first_steps.push_back(history.front().step);
    const int step = history.back().step;
    asked_at.push_back(step);
    ActionChunk c;
    for (int k = 0; k < horizon_; ++k) c.actions.push_back({Code(step, k), 0.f, 0.2f, -1.f});
    return c;
  }
  static float Code(int step, int k) { return 0.0001f * (100 * step + k); }
  std::vector<int> asked_at, history_sizes, first_steps;

 private:
  int horizon_;
  std::mutex mutex_;
};

class ActionLog final : public EpisodeObserver {
 public:
  bool WantsImages(int) const override { return false; }
  void OnStep(int, const ObservationFrame&, const Action& a, const TabletopEnv&) override {
    x.push_back(a[0]);
  }
  void OnEnd(int, const EpisodeResult&) override {}
  std::vector<float> x;
};

EpisodeResult RunOne(StepEchoSource& source, const RolloutOptions& options, ActionLog* log) {
  auto env = testing::MakeEnv(TaskKind::kLift);
  return RunEpisode(*env, source, options, 0, 0, log);
}

TEST(Rollout, ExecutesNActionStepsOfEachChunk) {
  StepEchoSource source(8);
  ActionLog log;
  RolloutOptions o;
  o.n_action_steps = 4;
  const EpisodeResult r = RunOne(source, o, &log);
  EXPECT_EQ(r.length, MaxSteps(TaskKind::kLift));
  EXPECT_FALSE(r.subgoal);  // the echo policy never closes on the cube
  ASSERT_EQ(source.asked_at.size(), static_cast<size_t>((r.length + 3) / 4));
  for (size_t i = 0; i < source.asked_at.size(); ++i)
    EXPECT_EQ(source.asked_at[i], 4 * static_cast<int>(i));
  for (int t = 0; t < r.length; ++t)
    EXPECT_FLOAT_EQ(log.x[t], StepEchoSource::Code(t - t % 4, t % 4));
  EXPECT_EQ(r.latency_ms.size(), source.asked_at.size());
}

TEST(Rollout, HistoryIsPaddedWithTheFirstFrame) {
  StepEchoSource source(2);
  RolloutOptions o;
  o.n_obs_steps = 3;
  RunOne(source, o, nullptr);
  ASSERT_GE(source.first_steps.size(), 3u);
  for (int n : source.history_sizes) EXPECT_EQ(n, 3);
  EXPECT_EQ(source.first_steps[0], 0);  // steps 0, 0, 0
  EXPECT_EQ(source.first_steps[1], 0);  // asked at 2: steps 0, 1, 2
  EXPECT_EQ(source.first_steps[2], 2);  // asked at 4: steps 2, 3, 4
}

TEST(Rollout, EarlyRequestSkipsTheActionsAlreadyTaken) {
  StepEchoSource source(8);
  ActionLog log;
  RolloutOptions o;
  o.n_action_steps = 4;
  o.early_request = 2;
  const EpisodeResult r = RunOne(source, o, &log);
  // First chunk from step 0 runs steps 0..3; at step 1 (2 left) the next is asked with the frame
  // of step 1, and its actions for steps 4..7 are its indices 3..6.
  ASSERT_GE(source.asked_at.size(), 2u);
  EXPECT_EQ(source.asked_at[0], 0);
  EXPECT_EQ(source.asked_at[1], 1);
  for (int t = 0; t < 4; ++t) EXPECT_FLOAT_EQ(log.x[t], StepEchoSource::Code(0, t));
  for (int t = 4; t < 8; ++t) EXPECT_FLOAT_EQ(log.x[t], StepEchoSource::Code(1, t - 1));
  EXPECT_EQ(r.length, MaxSteps(TaskKind::kLift));
}

TEST(Rollout, TemporalEnsemblingAsksEveryStepAndAveragesOverlappingChunks) {
  StepEchoSource source(3);
  ActionLog log;
  RolloutOptions o;
  o.temporal_ensemble_k = 0.0;  // equal weights
  RunOne(source, o, &log);
  EXPECT_EQ(static_cast<int>(source.asked_at.size()), MaxSteps(TaskKind::kLift));
  // Step 5 is covered by the chunks asked at 3, 4, 5 (indices 2, 1, 0).
  const float expected =
      (StepEchoSource::Code(3, 2) + StepEchoSource::Code(4, 1) + StepEchoSource::Code(5, 0)) / 3;
  EXPECT_NEAR(log.x[5], expected, 1e-6);
}

class FailingSource final : public ActionSource {
 public:
  SourceNeeds needs() const override {
    return {.images = false, .privileged_state = false, .cameras = {}};
  }
  void reset(const EpisodeInfo&) override {}
  ActionChunk next(std::span<const ObservationFrame>) override {
    throw ActionSourceError("server went away");
  }
};

TEST(Rollout, AFailingSourceFailsTheEpisodeWithItsMessage) {
  RolloutOptions o;
  o.episodes = 2;
  o.progress = false;
  EnvConfig c;
  const RolloutSummary s = RunRollouts(
      c, [](int) { return std::make_unique<FailingSource>(); }, o);
  EXPECT_EQ(s.successes, 0);
  EXPECT_EQ(s.failed_with_error, 2);
  EXPECT_EQ(s.episodes[0].error, "server went away");
}

RolloutSummary Oracle(TaskKind task, int episodes, int parallel, std::uint64_t seed = 100) {
  EnvConfig c;
  c.task = task;
  RolloutOptions o;
  o.episodes = episodes;
  o.parallel = parallel;
  o.seed = seed;
  o.progress = false;
  return RunRollouts(
      c, [task](int) { return std::make_unique<ScriptedExpert>(task); }, o);
}

// Reads the front camera: records, at every request, the depth of every frame it was given.
class DepthRecorder final : public ActionSource {
 public:
  SourceNeeds needs() const override {
    return {.images = true, .privileged_state = false, .cameras = {"front"}};
  }
  void reset(const EpisodeInfo&) override {}
  ActionChunk next(std::span<const ObservationFrame> history) override {
    std::vector<std::vector<float>> frames;
    for (const ObservationFrame& f : history) {
      const CameraView* v = f.View("front");
      frames.push_back(v ? v->depth : std::vector<float>{});
    }
    seen.push_back(std::move(frames));
    ActionChunk c;
    for (int k = 0; k < 8; ++k) c.actions.push_back({0.01f * k, 0.f, 0.15f, 1.f});
    return c;
  }
  std::vector<std::vector<std::vector<float>>> seen;
};

class EveryFrame final : public EpisodeObserver {
 public:
  bool WantsImages(int) const override { return true; }
  void OnStep(int, const ObservationFrame&, const Action&, const TabletopEnv&) override {}
  void OnEnd(int, const EpisodeResult&) override {}
};

TEST(Rollout, RequestsSeeTheSameImagesWhenOnlyTheFramesTheyReadAreRendered) {
  RolloutOptions o;
  o.n_obs_steps = 3;
  o.n_action_steps = 8;
  auto lazy_env = testing::MakeEnv(TaskKind::kLift, Variant::kDepthNoise);
  auto full_env = testing::MakeEnv(TaskKind::kLift, Variant::kDepthNoise);
  DepthRecorder lazy, full;
  EveryFrame observer;  // an observer that wants images makes every frame render
  RunEpisode(*lazy_env, lazy, o, 0, 21, nullptr);
  RunEpisode(*full_env, full, o, 0, 21, &observer);
  ASSERT_EQ(lazy.seen.size(), full.seen.size());
  ASSERT_GT(lazy.seen.size(), 3u);
  for (size_t q = 0; q < lazy.seen.size(); ++q) {
    ASSERT_EQ(lazy.seen[q].size(), 3u);
    for (size_t k = 0; k < 3; ++k) {
      EXPECT_FALSE(lazy.seen[q][k].empty()) << "request " << q << " frame " << k;
      EXPECT_EQ(lazy.seen[q][k], full.seen[q][k]) << "request " << q << " frame " << k;
    }
  }
}

TEST(Rollout, OracleSolvesLiftStackAndPush) {
  for (TaskKind task : {TaskKind::kLift, TaskKind::kStack, TaskKind::kPush}) {
    const RolloutSummary s = Oracle(task, 6, 1);
    EXPECT_GE(s.successes, 5) << TaskName(task);
    EXPECT_GE(s.subgoals, s.successes) << TaskName(task);  // a success has passed the first stage
    for (const EpisodeResult& e : s.episodes) EXPECT_TRUE(!e.success || e.subgoal);
    EXPECT_EQ(s.failed_with_error, 0);
    EXPECT_LE(s.wilson_low, s.success_rate);
    EXPECT_GE(s.wilson_high, s.success_rate);
    EXPECT_GT(s.mean_length, 10);
  }
}

TEST(Rollout, ParallelEnvironmentsGiveTheSameEpisodesAsOne) {
  const RolloutSummary one = Oracle(TaskKind::kStack, 4, 1, 7);
  const RolloutSummary two = Oracle(TaskKind::kStack, 4, 2, 7);
  ASSERT_EQ(one.episodes.size(), two.episodes.size());
  for (size_t i = 0; i < one.episodes.size(); ++i) {
    EXPECT_EQ(one.episodes[i].seed, two.episodes[i].seed);
    EXPECT_EQ(one.episodes[i].success, two.episodes[i].success);
    EXPECT_EQ(one.episodes[i].length, two.episodes[i].length);
  }
}

TEST(Rollout, StopAfterSuccessesRunsNoMoreThanNeeded) {
  EnvConfig c;
  RolloutOptions o;
  o.episodes = 20;
  o.stop_after_successes = 3;
  o.progress = false;
  const RolloutSummary s = RunRollouts(
      c, [](int) { return std::make_unique<ScriptedExpert>(TaskKind::kLift); }, o);
  EXPECT_GE(s.successes, 3);
  EXPECT_LT(s.episodes.size(), 20u);
}

}  // namespace
}  // namespace omnid::sim
