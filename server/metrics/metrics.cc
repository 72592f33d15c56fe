#include "metrics/metrics.h"

#include <prometheus/counter.h>
#include <prometheus/exposer.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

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
  pm::Family<pm::Counter>* evictions;
  pm::Family<pm::Counter>* reloads;
  pm::Gauge* inflight;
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
  f_->requests = &pm::BuildCounter()
                      .Name("omnid_requests_total")
                      .Help("Predict requests by policy and final status code")
                      .Register(*registry_);
  f_->latency = &pm::BuildHistogram()
                     .Name("omnid_request_latency_seconds")
                     .Help("Request latency by phase (total, queue, preprocess, encode, denoise)")
                     .Register(*registry_);
  f_->expert_calls = &pm::BuildCounter()
                          .Name("omnid_expert_calls_total")
                          .Help("Plugin calls by policy, expert and call (encode, predict)")
                          .Register(*registry_);
  f_->expert_batch = &pm::BuildHistogram()
                          .Name("omnid_expert_batch_size")
                          .Help("Rows per plugin call by policy, expert and call")
                          .Register(*registry_);
  f_->tick_rows = &pm::BuildHistogram()
                       .Name("omnid_engine_tick_rows")
                       .Help("Requests advanced by one engine tick")
                       .Register(*registry_);
  f_->tick_seconds =
      &pm::BuildHistogram()
           .Name("omnid_engine_tick_seconds")
           .Help(
               "Wall time of one engine tick (stage=denoise: every expert call of the tick) "
               "or one encode batch (stage=encode)")
           .Register(*registry_);
  f_->exp_requests = &pm::BuildCounter()
                          .Name("omnid_experiment_requests_total")
                          .Help("Predict requests served under an experiment arm")
                          .Register(*registry_);
  f_->exp_outcomes = &pm::BuildCounter()
                          .Name("omnid_experiment_outcomes_total")
                          .Help("Reported episode outcomes by experiment, arm and outcome")
                          .Register(*registry_);
  f_->exp_reward = &pm::BuildCounter()
                        .Name("omnid_experiment_reward_total")
                        .Help("Sum of reported rewards by experiment and arm")
                        .Register(*registry_);
  f_->frame_cache = &pm::BuildCounter()
                         .Name("omnid_frame_cache_total")
                         .Help(
                             "Per-frame expert features of StreamPredict sessions: reused (hit) or "
                             "encoded (miss)")
                         .Register(*registry_);
  f_->evictions = &pm::BuildCounter()
                       .Name("omnid_state_evictions_total")
                       .Help(
                           "Per-robot state evicted, by what (stream_history, sensor_health, "
                           "experiment_episode) and why (lru, ttl)")
                       .Register(*registry_);
  f_->reloads = &pm::BuildCounter()
                     .Name("omnid_config_reloads_total")
                     .Help("Configuration reloads by result (ok, failed)")
                     .Register(*registry_);
  f_->generation =
      &pm::BuildGauge()
           .Name("omnid_config_generation")
           .Help("Generation of the loaded policies, models and experiments (+1 per reload)")
           .Register(*registry_)
           .Add({});
  f_->inflight = &pm::BuildGauge()
                      .Name("omnid_inflight_requests")
                      .Help("Requests accepted and not yet answered")
                      .Register(*registry_)
                      .Add({});
  f_->policies = &pm::BuildGauge()
                      .Name("omnid_policies_loaded")
                      .Help("Policies loaded and serving")
                      .Register(*registry_)
                      .Add({});
}

Metrics::~Metrics() = default;

int Metrics::Serve(const std::string& listen) {
  if (listen.empty()) return -1;
  exposer_ = std::make_unique<pm::Exposer>(listen);
  exposer_->RegisterCollectable(registry_);
  const auto ports = exposer_->GetListeningPorts();
  return ports.empty() ? -1 : ports[0];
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
