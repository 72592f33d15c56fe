#include "metrics/metrics.h"

#include <prometheus/counter.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>
#include <prometheus/text_serializer.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <sstream>

namespace omnid {

namespace pm = prometheus;

struct Metrics::Families {
  pm::Family<pm::Counter>* requests;
  pm::Family<pm::Histogram>* latency;
  pm::Family<pm::Counter>* expert_calls;
  pm::Family<pm::Histogram>* expert_batch;
  pm::Family<pm::Histogram>* tick_rows;
  pm::Family<pm::Histogram>* tick_seconds;
  pm::Family<pm::Counter>* exp_requests;
  pm::Family<pm::Counter>* exp_outcomes;
  pm::Family<pm::Counter>* exp_reward;
  pm::Family<pm::Counter>* frame_cache;
  pm::Family<pm::Counter>* preprocess;
  pm::Family<pm::Counter>* stage_seconds;
  pm::Family<pm::Counter>* evictions;
  pm::Family<pm::Counter>* reloads;
  pm::Gauge* inflight;
  pm::Gauge* rss;
  pm::Gauge* policies;
  pm::Gauge* generation;
};

namespace {
const pm::Histogram::BucketBoundaries kLatencyBuckets = {
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025,
    0.05,   0.1,     0.25,   0.5,   1,      2.5,   5,    10};
const pm::Histogram::BucketBoundaries kBatchBuckets = {1, 2, 4, 8, 16, 32, 64, 128, 256};
}  // namespace

Metrics::Metrics() : registry_(std::make_shared<pm::Registry>()), f_(new Families) {
  pm::Registry& r = *registry_;
  auto counter = [&](const char* name, const char* help) {
    return &pm::BuildCounter().Name(name).Help(help).Register(r);
  };
  auto histogram = [&](const char* name, const char* help) {
    return &pm::BuildHistogram().Name(name).Help(help).Register(r);
  };
  auto gauge = [&](const char* name, const char* help) {
    return &pm::BuildGauge().Name(name).Help(help).Register(r).Add({});
  };
  f_->requests =
      counter("omnid_requests_total", "Predict requests by policy and final status code");
  f_->latency = histogram("omnid_request_latency_seconds",
                          "Request latency by phase (total, queue, preprocess, encode, denoise)");
  f_->expert_calls = counter("omnid_expert_calls_total",
                             "Plugin calls by policy, expert and call (encode, predict)");
  f_->expert_batch =
      histogram("omnid_expert_batch_size", "Rows per plugin call by policy, expert and call");
  f_->tick_rows = histogram("omnid_engine_tick_rows", "Requests advanced by one engine tick");
  f_->tick_seconds =
      histogram("omnid_engine_tick_seconds",
                "Wall time of one engine tick (stage=denoise: every expert call of the tick) "
                "or one encode batch (stage=encode)");
  f_->exp_requests =
      counter("omnid_experiment_requests_total", "Predict requests served under an experiment arm");
  f_->exp_outcomes = counter("omnid_experiment_outcomes_total",
                             "Reported episode outcomes by experiment, arm and outcome");
  f_->exp_reward =
      counter("omnid_experiment_reward_total", "Sum of reported rewards by experiment and arm");
  f_->frame_cache = counter(
      "omnid_frame_cache_total",
      "Per-frame expert features of StreamPredict sessions: reused (hit) or encoded (miss)");
  f_->stage_seconds = counter(
      "omnid_stage_seconds_total",
      "Wall seconds spent per stage of the request path, by policy and stage (decode, prepare, "
      "plan, encode/<expert>, gate/<gate>, denoise/<expert>, vjp/<expert>, sampler, result, "
      "map, respond)");
  f_->preprocess =
      counter("omnid_preprocess_total",
              "Request preparation work: images decoded, resized, depth images unprojected, and "
              "StreamPredict frames reused as prepared (op)");
  f_->evictions = counter(
      "omnid_state_evictions_total",
      "Per-robot state evicted, by what (stream_session, experiment_episode) and why (lru, ttl)");
  f_->reloads =
      counter("omnid_config_reloads_total", "Configuration reloads by result (ok, failed)");
  f_->generation =
      gauge("omnid_config_generation",
            "Generation of the loaded policies, models and experiments (+1 per reload)");
  f_->inflight = gauge("omnid_inflight_requests", "Requests accepted and not yet answered");
  f_->rss = gauge("omnid_process_resident_memory_bytes",
                  "Resident memory of the server process (read at each scrape)");
  f_->policies = gauge("omnid_policies_loaded", "Policies loaded and serving");
}

Metrics::~Metrics() = default;

std::string Metrics::Text() const {
  long pages = 0, resident = 0;  // /proc/self/statm: size, resident (pages)
  if (FILE* f = std::fopen("/proc/self/statm", "r")) {
    if (std::fscanf(f, "%ld %ld", &pages, &resident) == 2)
      f_->rss->Set(double(resident) * double(sysconf(_SC_PAGESIZE)));
    std::fclose(f);
  }
  std::ostringstream out;
  pm::TextSerializer().Serialize(out, registry_->Collect());
  return out.str();
}

namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The q-quantile of a histogram, linear within the bucket it falls in (Prometheus's
// histogram_quantile).
double Quantile(const pm::ClientMetric::Histogram& h, double q) {
  if (h.sample_count == 0) return 0;
  const double rank = q * double(h.sample_count);
  double lower = 0, below = 0;
  for (const auto& b : h.bucket) {
    if (double(b.cumulative_count) >= rank) {
      if (std::isinf(b.upper_bound)) return lower;
      const double in = double(b.cumulative_count) - below;
      return in > 0 ? lower + (b.upper_bound - lower) * (rank - below) / in : b.upper_bound;
    }
    lower = b.upper_bound;
    below = double(b.cumulative_count);
  }
  return lower;
}

std::map<std::string, std::string> LabelMap(const pm::ClientMetric& m) {
  std::map<std::string, std::string> out;
  for (const auto& l : m.label) out[l.name] = l.value;
  return out;
}

}  // namespace

std::vector<LatencySummary> Metrics::Latencies() const {
  std::vector<LatencySummary> out;
  for (const auto& fam : registry_->Collect()) {
    if (fam.name != "omnid_request_latency_seconds") continue;
    for (const auto& m : fam.metric) {
      auto labels = LabelMap(m);
      const auto& h = m.histogram;
      out.push_back({labels["policy"], labels["phase"], h.sample_count, 1000 * Quantile(h, 0.5),
                     1000 * Quantile(h, 0.95), 1000 * Quantile(h, 0.99),
                     h.sample_count ? 1000 * h.sample_sum / double(h.sample_count) : 0.0});
    }
  }
  return out;
}

std::vector<CounterSample> Metrics::Counters(const std::string& family) const {
  std::vector<CounterSample> out;
  for (const auto& fam : registry_->Collect())
    if (fam.name == family)
      for (const auto& m : fam.metric) out.push_back({LabelMap(m), m.counter.value});
  return out;
}

void Metrics::RequestError(const std::string& policy, const char* code,
                           const std::string& message) {
  std::lock_guard<std::mutex> lock(activity_mu_);
  errors_.push_back({Now(), policy, code, message.substr(0, 300)});
  while (errors_.size() > kErrors) errors_.pop_front();
}

void Metrics::RobotSeen(const std::string& robot_id, const std::string& policy, bool stream) {
  if (robot_id.empty()) return;
  std::lock_guard<std::mutex> lock(activity_mu_);
  RobotActivity& a = robots_[robot_id.substr(0, 256)];
  a = {robot_id.substr(0, 256), policy.substr(0, 256), Now(), stream};
  if (robots_.size() <= kRobots) return;
  auto oldest = robots_.begin();
  for (auto it = robots_.begin(); it != robots_.end(); ++it)
    if (it->second.unix_time < oldest->second.unix_time) oldest = it;
  robots_.erase(oldest);
}

std::vector<ErrorRecord> Metrics::RecentErrors() const {
  std::lock_guard<std::mutex> lock(activity_mu_);
  return {errors_.begin(), errors_.end()};
}

std::vector<RobotActivity> Metrics::Robots() const {
  std::lock_guard<std::mutex> lock(activity_mu_);
  std::vector<RobotActivity> out;
  for (const auto& [id, a] : robots_) out.push_back(a);
  return out;
}

void Metrics::RequestDone(const std::string& policy, const char* code, const RequestTimings* t) {
  f_->requests->Add({{"policy", policy}, {"code", code}}).Increment();
  if (t == nullptr) return;
  auto obs = [&](const char* phase, double v) {
    f_->latency->Add({{"policy", policy}, {"phase", phase}}, kLatencyBuckets).Observe(v);
  };
  obs("total", t->total_s);
  obs("queue", t->queue_s);
  obs("preprocess", t->preprocess_s);
  obs("encode", t->encode_s);
  obs("denoise", t->denoise_s);
}

void Metrics::ExpertCall(const std::string& policy, const std::string& expert, const char* call,
                         int batch) {
  const pm::Labels labels{{"policy", policy}, {"expert", expert}, {"call", call}};
  f_->expert_calls->Add(labels).Increment();
  f_->expert_batch->Add(labels, kBatchBuckets).Observe(batch);
}

void Metrics::InflightAdd(double delta) {
  f_->inflight->Increment(delta);
}

void Metrics::EngineRows(int rows) {
  f_->tick_rows->Add({}, kBatchBuckets).Observe(rows);
}

void Metrics::EngineStage(const char* stage, double seconds) {
  f_->tick_seconds->Add({{"stage", stage}}, kLatencyBuckets).Observe(seconds);
}

void Metrics::PoliciesLoaded(int n) {
  f_->policies->Set(n);
}

void Metrics::FrameCache(bool hit) {
  f_->frame_cache->Add({{"result", hit ? "hit" : "miss"}}).Increment();
}

void Metrics::Preparation(int decoded, int resized, int unprojected, int reused_frames) {
  const std::pair<const char*, int> ops[] = {{"decoded", decoded},
                                             {"resized", resized},
                                             {"unprojected", unprojected},
                                             {"reused_frame", reused_frames}};
  for (const auto& [op, n] : ops)
    if (n > 0) f_->preprocess->Add({{"op", op}}).Increment(n);
}

void Metrics::StageTime(const std::string& policy, const std::string& stage, double seconds) {
  f_->stage_seconds->Add({{"policy", policy}, {"stage", stage}}).Increment(seconds);
}

void Metrics::Evicted(const std::string& what, const std::string& why, int n) {
  f_->evictions->Add({{"what", what}, {"why", why}}).Increment(n);
}

void Metrics::ConfigGeneration(uint64_t generation) {
  f_->generation->Set(double(generation));
}

void Metrics::ReloadDone(bool ok) {
  f_->reloads->Add({{"result", ok ? "ok" : "failed"}}).Increment();
}

void Metrics::ExperimentRequest(const std::string& experiment, const std::string& arm) {
  f_->exp_requests->Add({{"experiment", experiment}, {"arm", arm}}).Increment();
}

void Metrics::ExperimentOutcome(const std::string& experiment, const std::string& arm, bool success,
                                double reward) {
  f_->exp_outcomes
      ->Add(
          {{"experiment", experiment}, {"arm", arm}, {"outcome", success ? "success" : "failure"}})
      .Increment();
  f_->exp_reward->Add({{"experiment", experiment}, {"arm", arm}}).Increment(reward);
}

}  // namespace omnid
