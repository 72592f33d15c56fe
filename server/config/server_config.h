// ServerConfig and PolicyConfig: what config/server.yaml and config/policies/*.yaml say, with
// every relative path resolved against the folder of the file that names it. A bad file is
// reported with the file, the key and what was expected.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "common/status.h"

namespace omnid {

struct BatchingConfig {
  bool enabled = true;     // false: one request at a time (the baseline omnid-bench compares to)
  int max_batch = 64;      // rows per expert call
  int max_delay_us = 200;  // how long an idle engine waits for company before starting
};

struct ThreadsConfig {
  int preprocess = 2;  // threads that validate and decode requests
  int encode = 1;      // threads that encode joined requests (0: encode on the engine thread)
  int engine = 1;      // threads that run one tick's expert calls (experts in parallel)
};

struct LimitsConfig {
  long long max_request_bytes = 32ll << 20;
  int max_views = 8;
  int max_history = 16;
  int max_inflight = 256;  // beyond it: RESOURCE_EXHAUSTED at once
  int max_image_side = 4096;
  int max_sampler_steps = 1000;
  int max_extra_values = 1 << 20;
  long long max_request_pixels = 1ll << 22;  // all images of one request, measured before decoding
  int max_string_bytes = 256;  // robot_id, episode_id, policy, profile, experiment, map keys
  long long max_queued_bytes = 256ll << 20;  // wire bytes of admitted, unanswered requests
  // SIGTERM: health turns NOT_SERVING and the server keeps serving drain_delay_s (load balancers
  // and Kubernetes stop routing to it), then stops accepting and gives in-flight calls
  // drain_timeout_s to finish. terminationGracePeriodSeconds must exceed their sum.
  double drain_delay_s = 0.0;
  double drain_timeout_s = 30.0;
  // Bounded per-robot state: StreamPredict sessions and the experiments' episode maps. Beyond
  // the count the least recently used goes; idle past the time it goes too.
  int max_sessions = 4096;
  double session_idle_s = 600;
  int max_episodes = 100000;  // per experiment
  double episode_idle_s = 86400;
};

// TLS for the gRPC port: a certificate and key, and for mTLS the CA that signs client certificates.
struct TlsConfig {
  std::string cert, key, client_ca;
  bool require_client_cert = false;
  bool enabled() const { return !cert.empty(); }
};

// Bearer tokens: a file of hashed secrets with scopes (service/auth.h); empty = no check.
struct AuthConfig {
  std::string tokens;
  bool open_health = true;  // grpc.health.v1 and reflection need no token
};

// Where experiment outcomes live: SQLite (one server) or PostgreSQL (a fleet of replicas).
struct OutcomesConfig {
  std::string backend = "sqlite";  // sqlite | postgres
  std::string path;                // sqlite: the file ("" = in memory)
  std::string dsn;                 // postgres: a libpq connection string
  double refresh_s = 1.0;          // postgres: how often other replicas' outcomes are read in
  std::vector<std::string>
      module_dirs;  // where libomnid_outcomes_postgres.so is (the plugin folders)
};

struct SamplerConfig {
  std::string kind = "ddim";  // ddpm | ddim | edm | consistency | flow
  int steps = 10;
  float eta = 0.0f;
  std::vector<double> sigmas;   // consistency: the chain of noise levels (empty: the default)
  std::string method = "heun";  // edm, flow: euler | heun
  int candidates =
      8;  // bid: candidate chunks per request (only the bid method samples more than 1)
};

// Real-time chunking (docs/realtime.md).
struct RealTimeConfig {
  std::string method;             // rtc | inpaint | bid; "" = rtc where every expert has vjp
  std::string fallback = "none";  // none | inpaint: what rtc becomes without vjp
  double beta_max = 5.0;          // rtc's guidance ceiling
  std::string schedule = "exp";   // exp | linear | hard
  int bid_weak_steps = 0;         // bid: > 0 contrasts against candidates at this many steps
};

struct ExpertRef {
  std::string name;         // the name weights refer to
  std::string config_path;  // .../<model>/expert.yaml
  std::string plugin;       // the expert.yaml's `plugin`
};

struct GateRef {
  std::string name;
  std::string config_path;  // .../<model>/gate.yaml
  std::string plugin;
};

using WeightMap = std::map<std::string, float>;

struct PolicyConfig {
  std::string file;
  std::string name;
  std::vector<ExpertRef> experts;
  WeightMap weights;  // defaults; missing experts get 0; empty = uniform
  std::map<std::string, WeightMap> profiles;
  SamplerConfig sampler;
  std::string composition = "convex";  // convex | linear | l2
  std::vector<GateRef> gates;  // `gate: g` or `gates: [g1, g2]`: the weights are their product
  int n_action_steps = 0;      // 0 = the experts'
  std::string default_experiment;
  RealTimeConfig real_time;
};

struct ServerConfig {
  std::string file;
  // Loopback unless the config says otherwise: a server is opened to the network on purpose.
  std::string listen = "127.0.0.1:50051";
  std::string metrics_listen = "127.0.0.1:9464";
  std::string health_agent_listen;  // HAProxy agent-check port ("" = none)
  bool status_pages = true;         // /status and /experiments/<name> on the metrics port
  bool warmup = true;               // NOT_SERVING until every policy ran its warm-up chunks
  std::vector<std::string> plugin_dirs;
  std::string model_repository;
  std::vector<PolicyConfig> policies;
  std::vector<std::string> experiment_files;
  std::string outcomes_db;  // = outcomes.path (the older key)
  OutcomesConfig outcomes;
  TlsConfig tls;
  AuthConfig auth;
  BatchingConfig batching;
  ThreadsConfig threads;
  LimitsConfig limits;
};

// Reads server.yaml and every policy it names. Errors name the file and key.
Status LoadServerConfig(const std::string& path, ServerConfig* out);
Status LoadPolicyConfig(const std::string& path, const std::string& model_repository,
                        PolicyConfig* out);

}  // namespace omnid
