// Metrics: the server's Prometheus families (names prefixed omnid_) and their text for /metrics
// (served by server/http).
// All methods are thread-safe.
#pragma once

#include <memory>
#include <string>

namespace prometheus {
class Registry;
}  // namespace prometheus

namespace omnid {

struct RequestTimings {
  double queue_s = 0, preprocess_s = 0, encode_s = 0, denoise_s = 0, total_s = 0;
};

class Metrics {
 public:
  Metrics();
  ~Metrics();

  // Every family in Prometheus's text exposition format (version 0.0.4), for GET /metrics.
  std::string Text() const;

  void RequestDone(const std::string& policy, const char* code, const RequestTimings* timings);
  void ExpertCall(const std::string& policy, const std::string& expert, const char* call,
                  int batch);
  void InflightAdd(double delta);
  void EngineRows(int rows);  // rows advanced in one engine tick
  // Wall time of one engine tick's expert calls ("denoise") or of one encode-stage batch
  // ("encode").
  void EngineStage(const char* stage, double seconds);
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
};

}  // namespace omnid
