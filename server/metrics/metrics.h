// Metrics: the server's Prometheus families (names prefixed omnid_) and their text for /metrics
// (served by server/http).
// All methods are thread-safe.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace prometheus {
class Registry;
}  // namespace prometheus

namespace omnid {

struct RequestTimings {
  double queue_s = 0, preprocess_s = 0, encode_s = 0, denoise_s = 0, total_s = 0;
};

// What the status page reads back (server/service/status_pages.h).
struct LatencySummary {
  std::string policy, phase;
  uint64_t count = 0;
  double p50_ms = 0, p95_ms = 0, p99_ms = 0, mean_ms = 0;
};
struct CounterSample {
  std::map<std::string, std::string> labels;
  double value = 0;
};
struct ErrorRecord {
  double unix_time = 0;
  std::string policy, code, message;
};
struct RobotActivity {
  std::string robot_id, policy;
  double unix_time = 0;  // last request
  bool stream = false;
};

class Metrics {
 public:
  Metrics();
  ~Metrics();

  // Every family in Prometheus's text exposition format (version 0.0.4), for GET /metrics.
  std::string Text() const;
  // Read back for the status page: latency quantiles per policy and phase (interpolated in the
  // histogram's buckets), and a counter family's samples.
  std::vector<LatencySummary> Latencies() const;
  std::vector<CounterSample> Counters(const std::string& family) const;
  // The latest failed requests (at most kErrors) and the robots seen lately (at most kRobots,
  // the least recently seen dropped first).
  void RequestError(const std::string& policy, const char* code, const std::string& message);
  void RobotSeen(const std::string& robot_id, const std::string& policy, bool stream);
  std::vector<ErrorRecord> RecentErrors() const;
  std::vector<RobotActivity> Robots() const;
  static constexpr size_t kErrors = 50, kRobots = 4096;

  void RequestDone(const std::string& policy, const char* code, const RequestTimings* timings);
  void ExpertCall(const std::string& policy, const std::string& expert, const char* call,
                  int batch);
  void InflightAdd(double delta);
  void EngineRows(int rows);  // rows advanced in one engine tick
  // Wall time of one engine tick's expert calls ("denoise") or of one encode-stage batch
  // ("encode").
  void EngineStage(const char* stage, double seconds);
  // Wall time spent in one stage of a request's path, summed (omnid_stage_seconds_total{policy,
  // stage}): decode, prepare (resize, point clouds), plan (the rest of planning), encode/<expert>,
  // gate/<gate>, denoise/<expert>, vjp/<expert>, sampler (composition and steps), result,
  // map (request to engine) and respond (result to response). bench/profile.py reads it.
  void StageTime(const std::string& policy, const std::string& stage, double seconds);
  void PoliciesLoaded(int n);
  // Per-frame encoding of a StreamPredict session: a frame's features reused (hit) or encoded.
  void FrameCache(bool hit);
  // One request's preparation: images decoded, resized, depth images unprojected, and session
  // frames reused as prepared (omnid_preprocess_total{op}).
  void Preparation(int decoded, int resized, int unprojected, int reused_frames);
  // Per-robot state evicted (what: stream_history, sensor_health, experiment_episode; why: lru,
  // ttl).
  void Evicted(const std::string& what, const std::string& why, int n = 1);
  // The loaded configuration's generation (1 at start, +1 per successful reload).
  void ConfigGeneration(uint64_t generation);
  void ReloadDone(bool ok);
  // Per experiment and arm, so several replicas can be summed.
  void ExperimentRequest(const std::string& experiment, const std::string& arm);
  void ExperimentOutcome(const std::string& experiment, const std::string& arm, bool success,
                         double reward);

 private:
  struct Families;
  std::shared_ptr<prometheus::Registry> registry_;
  std::unique_ptr<Families> f_;
  mutable std::mutex activity_mu_;
  std::deque<ErrorRecord> errors_;
  std::map<std::string, RobotActivity> robots_;
};

// Adds the wall time of its scope to one stage of one policy (Metrics::StageTime).
class StageTimer {
 public:
  StageTimer(Metrics* m, const std::string& policy, std::string stage)
      : m_(m), policy_(policy), stage_(std::move(stage)), t0_(std::chrono::steady_clock::now()) {}
  ~StageTimer() {
    if (m_ == nullptr) return;
    m_->StageTime(policy_, stage_,
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count());
  }
  StageTimer(const StageTimer&) = delete;
  StageTimer& operator=(const StageTimer&) = delete;

 private:
  Metrics* m_;
  std::string policy_, stage_;
  std::chrono::steady_clock::time_point t0_;
};

}  // namespace omnid
