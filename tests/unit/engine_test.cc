// The engine on the Gaussian reference experts, without gRPC.
#include <gtest/gtest.h>

#include <future>

#include "engine/batcher.h"
#include "policy_fixture.h"

namespace omnid {
namespace {

using test::MakeGeneration;
using test::MustLoad;
using test::SubmitProto;

v1::PredictRequest Request(uint64_t seed, float wa = 0.5f, float proprio0 = 0.0f) {
  v1::PredictRequest r;
  r.set_policy("gab");
  for (int i = 0; i < 2; ++i) {
    auto* o = r.add_observations();
    o->add_proprio(proprio0);
    for (int k = 0; k < 3; ++k) o->add_proprio(0.0f);
  }
  (*r.mutable_weights())["ga"] = wa;
  (*r.mutable_weights())["gb"] = 1.0f - wa;
  r.set_seed(seed);
  return r;
}

// Parameter: {threads.encode, threads.engine}: encoding on the engine thread or on the encode
// stage, and one tick's expert calls on one thread or in parallel.
class EngineTest : public ::testing::TestWithParam<std::pair<int, int>> {
 protected:
  void SetUp() override {
    BatchingConfig b;
    b.max_batch = 64;
    b.max_delay_us = 20000;  // long enough that concurrent submissions share ticks
    ThreadsConfig threads;
    threads.preprocess = 2;
    threads.encode = GetParam().first;
    threads.engine = GetParam().second;
    engine_ = std::make_unique<Batcher>(b, LimitsConfig(), threads, &metrics_);
    std::map<std::string, std::shared_ptr<Policy>> p;
    p["gab"] = MustLoad("policies/gab.yaml");
    p["faulty"] = MustLoad("policies/faulty.yaml");
    engine_->SetGeneration(MakeGeneration(p));
  }

  // Submits all requests at once and waits for every answer.
  std::vector<std::pair<Status, v1::PredictResponse>> RunAll(
      const std::vector<v1::PredictRequest>& reqs) {
    std::vector<v1::PredictResponse> resp(reqs.size());
    std::vector<std::promise<Status>> done(reqs.size());
    for (size_t i = 0; i < reqs.size(); ++i) {
      SubmitProto(*engine_, reqs[i], &resp[i], Clock::time_point::max(), nullptr,
                  [&done, i](const Status& s) { done[i].set_value(s); });
    }
    std::vector<std::pair<Status, v1::PredictResponse>> out;
    for (size_t i = 0; i < reqs.size(); ++i) out.emplace_back(done[i].get_future().get(), resp[i]);
    return out;
  }

  Metrics metrics_;
  std::unique_ptr<Batcher> engine_;
};

TEST_P(EngineTest, SameRequestAndSeedGiveTheSameChunk) {
  auto a = RunAll({Request(11)});
  auto b = RunAll({Request(11)});
  auto c = RunAll({Request(12)});
  ASSERT_TRUE(a[0].first.ok()) << a[0].first.message();
  EXPECT_EQ(a[0].second.actions().size(), 16);
  EXPECT_TRUE(std::equal(a[0].second.actions().begin(), a[0].second.actions().end(),
                         b[0].second.actions().begin()));
  EXPECT_FALSE(std::equal(a[0].second.actions().begin(), a[0].second.actions().end(),
                          c[0].second.actions().begin()));
}

TEST_P(EngineTest, BatchingNeverChangesAResult) {
  const v1::PredictRequest probe = Request(42, 0.3f);
  const auto alone = RunAll({probe});
  ASSERT_TRUE(alone[0].first.ok());
  // 31 companions with other weights, seeds, samplers and step counts.
  std::vector<v1::PredictRequest> mixed;
  for (int i = 0; i < 31; ++i) {
    v1::PredictRequest r = Request(uint64_t(1000 + i), float(i % 11) / 10.0f);
    r.mutable_sampler()->set_kind(i % 3 == 0 ? "ddpm" : "ddim");
    r.mutable_sampler()->set_steps(uint32_t(i % 3 == 0 ? 20 + i : 5 + i % 12));
    mixed.push_back(r);
  }
  mixed.insert(mixed.begin() + 13, probe);
  const auto together = RunAll(mixed);
  const auto& a = alone[0].second.actions();
  const auto& b = together[13].second.actions();
  ASSERT_TRUE(together[13].first.ok());
  ASSERT_EQ(a.size(), b.size());
  double max_diff = 0;
  for (int i = 0; i < a.size(); ++i) max_diff = std::max(max_diff, double(std::abs(a[i] - b[i])));
  EXPECT_LE(max_diff, 1e-5);
  for (const auto& [s, r] : together) EXPECT_TRUE(s.ok()) << s.message();
}

TEST_P(EngineTest, APluginErrorFailsOnlyItsOwnRequest) {
  // The faulty expert fails predict for rows whose proprio[0] == 13; they share a batch.
  std::vector<v1::PredictRequest> reqs;
  for (int i = 0; i < 6; ++i) {
    v1::PredictRequest r = Request(uint64_t(i), 0.5f, i == 2 ? 13.0f : 0.0f);
    r.set_policy("faulty");
    r.clear_weights();
    reqs.push_back(r);
  }
  const auto out = RunAll(reqs);
  for (int i = 0; i < 6; ++i) {
    if (i == 2) {
      EXPECT_EQ(out[size_t(i)].first.code(), StatusCode::kInternal);
      EXPECT_NE(out[size_t(i)].first.message().find("faulty: predict trigger hit"),
                std::string::npos);
    } else {
      EXPECT_TRUE(out[size_t(i)].first.ok()) << out[size_t(i)].first.message();
    }
  }
}

TEST_P(EngineTest, UnknownPolicyIsNotFound) {
  v1::PredictRequest r = Request(1);
  r.set_policy("nope");
  EXPECT_EQ(RunAll({r})[0].first.code(), StatusCode::kNotFound);
}

TEST_P(EngineTest, PastDeadlineStopsTheWork) {
  v1::PredictRequest r = Request(1);
  v1::PredictResponse resp;
  std::promise<Status> done;
  SubmitProto(*engine_, r, &resp, Clock::now() - std::chrono::seconds(1), nullptr,
              [&](const Status& s) { done.set_value(s); });
  EXPECT_EQ(done.get_future().get().code(), StatusCode::kDeadlineExceeded);
}

TEST_P(EngineTest, CancelledRequestStops) {
  v1::PredictRequest r = Request(1);
  v1::PredictResponse resp;
  std::promise<Status> done;
  SubmitProto(
      *engine_, r, &resp, Clock::time_point::max(), [] { return true; },
      [&](const Status& s) { done.set_value(s); });
  EXPECT_EQ(done.get_future().get().code(), StatusCode::kCancelled);
}

TEST_P(EngineTest, StopAnswersEveryRequestExactlyOnce) {
  // Requests caught in every stage (queued, preparing, encoding, denoising) when Stop comes are
  // answered, either done or UNAVAILABLE, and none twice (a promise set twice would throw).
  std::vector<v1::PredictRequest> reqs;
  for (int i = 0; i < 48; ++i) reqs.push_back(Request(uint64_t(100 + i)));
  std::vector<v1::PredictResponse> resp(reqs.size());
  std::vector<std::promise<Status>> done(reqs.size());
  for (size_t i = 0; i < reqs.size(); ++i) {
    SubmitProto(*engine_, reqs[i], &resp[i], Clock::time_point::max(), nullptr,
                [&done, i](const Status& s) { done[i].set_value(s); });
  }
  engine_->Stop();
  for (size_t i = 0; i < reqs.size(); ++i) {
    auto f = done[i].get_future();
    ASSERT_EQ(f.wait_for(std::chrono::seconds(10)), std::future_status::ready) << "request " << i;
    const Status s = f.get();
    EXPECT_TRUE(s.ok() || s.code() == StatusCode::kUnavailable) << s.message();
  }
  EXPECT_EQ(engine_->inflight(), 0);
}

TEST_P(EngineTest, ReportsAppliedWeightsAndTheirSource) {
  v1::PredictRequest r = Request(3);
  r.clear_weights();
  r.set_profile("mostly_b");
  const auto out = RunAll({r});
  ASSERT_TRUE(out[0].first.ok());
  EXPECT_EQ(out[0].second.weight_source(), "profile");
  EXPECT_FLOAT_EQ(out[0].second.applied_weights().at("gb"), 0.75f);
}

INSTANTIATE_TEST_SUITE_P(Threads, EngineTest,
                         ::testing::Values(std::make_pair(0, 1), std::make_pair(1, 1),
                                           std::make_pair(1, 2), std::make_pair(2, 3)),
                         [](const auto& test) {
                           return "encode" + std::to_string(test.param.first) + "_engine" +
                                  std::to_string(test.param.second);
                         });

}  // namespace
}  // namespace omnid
