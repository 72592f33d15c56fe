// omnid-server: loads the policies named in server.yaml and serves omnid.v1.PolicyService,
// grpc.health.v1.Health and server reflection over gRPC, and Prometheus text at /metrics.
// SIGTERM (or SIGINT) stops accepting calls, lets in-flight calls finish and exits 0.
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <signal.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <thread>

#include "common/memory_trim.h"
#include "config/server_config.h"
#include "engine/batcher.h"
#include "http/http_server.h"
#include "metrics/metrics.h"
#include "service/auth.h"
#include "service/health_agent.h"
#include "service/operator_routes.h"
#include "service/policy_service.h"
#include "service/server_state.h"

namespace {

// The folder of this executable, to find plugins built beside it (build/bin -> build/plugins).
std::string ExeDir() {
  std::error_code ec;
  auto p = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::string(".") : p.parent_path().string();
}

struct Options {
  std::string config, listen, metrics_listen, health_agent_listen, outcomes;
  bool no_batching = false, check = false;
  int max_batch = 0;
};

int ParseOptions(int argc, char** argv, Options* o, CLI::App* app) {
  app->add_option("--config", o->config, "server.yaml")->required();
  app->add_option("--listen", o->listen,
                  "gRPC address (overrides server.yaml's listen; port 0 picks one)");
  app->add_option("--health-agent-listen", o->health_agent_listen,
                  "HAProxy agent-check address (overrides health_agent_listen; '' disables)");
  app->add_option("--metrics-listen", o->metrics_listen,
                  "Prometheus /metrics address (overrides metrics_listen; '' disables)");
  app->add_option("--outcomes", o->outcomes,
                  "the SQLite file of experiment outcomes (overrides outcomes_db; default: "
                  "$OMNID_STATE_DIR/outcomes.sqlite when OMNID_STATE_DIR is set, else in memory)");
  app->add_flag("--check", o->check,
                "load the configuration, plugins, models, policies and experiments, then exit "
                "(0: it would serve)");
  app->add_flag("--no-batching", o->no_batching,
                "one request at a time (batching.enabled: false), the baseline");
  app->add_option("--max-batch", o->max_batch, "overrides batching.max_batch")
      ->check(CLI::PositiveNumber);
  try {
    app->parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app->exit(e) == 0 ? 0 : 2;
  }
  return -1;
}

// Serves until SIGTERM or SIGINT; SIGHUP reloads the configuration.
void ServeUntilSignal(omnid::ServerState& state, const sigset_t& signals) {
  for (;;) {
    int sig = 0;
    sigwait(&signals, &sig);
    if (sig != SIGHUP) {
      std::cout << "omnid-server: signal " << sig << ", draining" << std::endl;
      return;
    }
    const omnid::Status s = state.Reload();
    if (s.ok())
      std::cout << "omnid-server: reloaded (asked by SIGHUP), generation " << state.generation_id()
                << std::endl;
    else
      std::cerr << "omnid-server: reload failed, generation " << state.generation_id()
                << " keeps serving: " << s.message() << std::endl;
  }
}

// TLS credentials from server.yaml's tls section (mTLS with client_ca), else insecure.
std::shared_ptr<grpc::ServerCredentials> Credentials(const omnid::TlsConfig& tls) {
  if (!tls.enabled()) return grpc::InsecureServerCredentials();
  auto read = [](const std::string& path) {
    std::ifstream f(path);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  };
  grpc::SslServerCredentialsOptions opt(
      tls.client_ca.empty()     ? GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE
      : tls.require_client_cert ? GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY
                                : GRPC_SSL_REQUEST_CLIENT_CERTIFICATE_AND_VERIFY);
  opt.pem_root_certs = tls.client_ca.empty() ? "" : read(tls.client_ca);
  opt.pem_key_cert_pairs.push_back({read(tls.key), read(tls.cert)});
  return grpc::SslServerCredentials(opt);
}

// grpc.health.v1 names: "" and omnid.v1.PolicyService are readiness (NOT_SERVING from SIGTERM
// on); "liveness" stays SERVING while the process drains (Kubernetes' livenessProbe).
constexpr char kLiveness[] = "liveness";

// Builds and starts the gRPC server on config.listen; null (and a message) if it cannot listen.
std::unique_ptr<grpc::Server> StartGrpc(const omnid::ServerConfig& config,
                                        omnid::PolicyService* service, int* port) {
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(config.listen, Credentials(config.tls), port);
  // The transport refuses messages over the limit itself, before they are buffered whole.
  builder.SetMaxReceiveMessageSize(
      int(std::min<long long>(config.limits.max_request_bytes, INT32_MAX)));
  builder.RegisterService(service);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (server == nullptr || *port == 0) {
    std::cerr << "omnid-server: cannot listen on " << config.listen << "\n";
    return nullptr;
  }
  // Policies are loaded before the port opens; readiness waits for their warm-up (ServeUntil).
  auto* health = server->GetHealthCheckService();
  health->SetServingStatus(omnid::v1::PolicyService::service_full_name(), false);
  health->SetServingStatus(kLiveness, true);
  health->SetServingStatus(false);
  return server;
}

void PrintBanner(const omnid::ServerConfig& config, int port, int metrics_port) {
  const std::string host = config.listen.substr(0, config.listen.rfind(':'));
  std::cout << "omnid-server: listening on " << host << ":" << port;
  if (metrics_port > 0)
    std::cout << ", metrics on "
              << config.metrics_listen.substr(0, config.metrics_listen.rfind(':')) << ":"
              << metrics_port;
  std::cout << (config.tls.enabled() ? " (TLS)" : "") << std::endl;
  if (config.experiment_files.empty()) return;
  if (config.outcomes.backend == "postgres")
    std::cout << "omnid-server: experiment outcomes in PostgreSQL" << std::endl;
  else if (!config.outcomes.path.empty())
    std::cout << "omnid-server: experiment outcomes in " << config.outcomes.path << std::endl;
  else
    std::cout << "omnid-server: experiment outcomes are kept in memory only (outcomes_db, "
                 "--outcomes or OMNID_STATE_DIR keeps them)"
              << std::endl;
}

// The configuration with the command line's overrides.
int LoadConfig(int argc, char** argv, omnid::ServerConfig* config, Options* opt) {
  CLI::App app{"omnid-server: serves composable robot diffusion policies over gRPC"};
  if (int rc = ParseOptions(argc, argv, opt, &app); rc >= 0) return rc;
  if (omnid::Status s = omnid::LoadServerConfig(opt->config, config); !s.ok()) {
    std::cerr << "omnid-server: bad configuration: " << s.message() << "\n";
    return 2;
  }
  if (app.count("--listen")) config->listen = opt->listen;
  if (app.count("--metrics-listen")) config->metrics_listen = opt->metrics_listen;
  if (app.count("--health-agent-listen")) config->health_agent_listen = opt->health_agent_listen;
  if (!opt->outcomes.empty()) {
    config->outcomes.backend = "sqlite";
    config->outcomes.path = config->outcomes_db = opt->outcomes;
  } else if (const char* dir = std::getenv("OMNID_STATE_DIR");
             dir != nullptr && *dir != '\0' && config->outcomes.backend == "sqlite" &&
             config->outcomes.path.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(dir, ec);
    config->outcomes.path = config->outcomes_db =
        (std::filesystem::path(dir) / "outcomes.sqlite").lexically_normal().string();
  }
  if (opt->no_batching) config->batching.enabled = false;
  if (opt->max_batch > 0) config->batching.max_batch = opt->max_batch;
  config->plugin_dirs.push_back(
      (std::filesystem::path(ExeDir()) / ".." / "plugins").lexically_normal().string());
  return -1;
}

// SIGTERM: NOT_SERVING first, serving on for drain_delay_s, then in-flight calls get
// drain_timeout_s.
void Drain(const omnid::LimitsConfig& limits, grpc::Server* server, omnid::HealthAgent* agent) {
  agent->SetServing(false);
  server->GetHealthCheckService()->SetServingStatus(false);  // "" and the service: not ready
  server->GetHealthCheckService()->SetServingStatus(kLiveness, true);  // but alive while draining
  if (limits.drain_delay_s > 0) {  // still serving while routers notice NOT_SERVING
    std::cout << "omnid-server: not serving; accepting calls for " << limits.drain_delay_s
              << " s more" << std::endl;
    std::this_thread::sleep_for(std::chrono::duration<double>(limits.drain_delay_s));
  }
  server->Shutdown(std::chrono::system_clock::now() +
                   std::chrono::milliseconds(int64_t(limits.drain_timeout_s * 1000)));
}

// --check: everything loads (the configuration, plugins, models, policies, experiments).
int Check(const omnid::ServerConfig& config, const Options& opt) {
  omnid::Metrics metrics;
  omnid::MemoryTrimmer trimmer(std::chrono::seconds(5));  // freed buffers back to the kernel
  omnid::Batcher batcher(config.batching, config.limits, config.threads, &metrics);
  omnid::ServerState state(config, opt.config, &metrics, &batcher);
  const omnid::Status s = state.Start();
  if (s.ok()) {
    for (const auto& name : batcher.generation()->Names())
      std::cout << "omnid-server: policy '" << name << "' loads\n";
    std::cout << "omnid-server: " << opt.config << " is valid" << std::endl;
  } else {
    std::cerr << "omnid-server: " << s.message() << "\n";
  }
  batcher.Stop();
  return s.ok() ? 0 : 1;
}

// What the metrics port's pages read.
omnid::OperatorSources OperatorSourcesFor(const omnid::ServerConfig& config,
                                          omnid::Metrics* metrics, omnid::Batcher* batcher,
                                          omnid::PolicyService* service, omnid::ServerState* state,
                                          omnid::TokenAuth* auth) {
  omnid::OperatorSources sources;
  sources.metrics = metrics;
  sources.batcher = batcher;
  sources.sessions = [service] { return service->open_sessions(); };
  sources.experiments = [state] { return state->experiments(); };
  sources.auth = config.auth.tokens.empty() ? nullptr : auth;
  sources.pages = config.status_pages;
  return sources;
}

// The HAProxy agent, when configured; it answers "down" until the warm-up is done.
bool StartAgent(const omnid::ServerConfig& config, omnid::HealthAgent* agent) {
  if (config.health_agent_listen.empty()) return true;
  int agent_port = -1;
  if (omnid::Status s = agent->Start(config.health_agent_listen, &agent_port); !s.ok()) {
    std::cerr << "omnid-server: " << s.message() << "\n";
    return false;
  }
  agent->SetServing(false);  // ready after the warm-up
  std::cout << "omnid-server: health agent on " << agent_port << std::endl;
  return true;
}

int Serve(const omnid::ServerConfig& config, const Options& opt, const sigset_t& signals) {
  omnid::Metrics metrics;
  int metrics_port = -1, port = 0;
  std::unique_ptr<omnid::TokenAuth> auth;
  if (omnid::Status s = omnid::TokenAuth::Create(config.auth.tokens, &auth); !s.ok()) {
    std::cerr << "omnid-server: bad tokens file: " << s.message() << "\n";
    return 2;
  }
  omnid::MemoryTrimmer trimmer(std::chrono::seconds(5));  // freed buffers back to the kernel
  omnid::Batcher batcher(config.batching, config.limits, config.threads, &metrics);
  omnid::ServerState state(config, opt.config, &metrics, &batcher);
  // Everything the service reads is in place before the port opens.
  if (omnid::Status s = state.Start(); !s.ok()) {
    std::cerr << "omnid-server: " << s.message() << "\n";
    return batcher.Stop(), 1;
  }
  omnid::PolicyService service(&batcher, config.limits, &metrics);
  service.SetExperimentHandlers(state.Handlers());
  service.SetAuth(config.auth.tokens.empty() ? nullptr : auth.get());
  service.SetReload(
      [&state](const std::string& who, auto done) { state.ReloadAsync(who, std::move(done)); });
  omnid::OperatorRoutes routes(
      OperatorSourcesFor(config, &metrics, &batcher, &service, &state, auth.get()));
  omnid::HttpServer http;
  if (!config.metrics_listen.empty()) {
    if (omnid::Status s = http.Start(
            config.metrics_listen, "metrics_listen",
            [&routes](const omnid::HttpRequest& r) { return routes.Handle(r); }, {}, &metrics_port);
        !s.ok()) {
      std::cerr << "omnid-server: " << s.message() << "\n";
      return batcher.Stop(), 1;
    }
  }
  std::unique_ptr<grpc::Server> server = StartGrpc(config, &service, &port);
  if (server == nullptr) return batcher.Stop(), 1;
  omnid::HealthAgent agent;
  if (!StartAgent(config, &agent)) return batcher.Stop(), 1;
  for (const auto& name : batcher.generation()->Names())
    std::cout << "omnid-server: loaded policy '" << name << "'\n";
  PrintBanner(config, port, metrics_port);
  auto* health = server->GetHealthCheckService();
  state.SetReadiness([health, &agent, &config](bool ready) {
    health->SetServingStatus(omnid::v1::PolicyService::service_full_name(), ready);
    health->SetServingStatus(ready);
    if (!config.health_agent_listen.empty()) agent.SetServing(ready);
  });
  state.WarmUpCurrent();
  std::cout << "omnid-server: serving" << std::endl;  // ready: warmed up
  ServeUntilSignal(state, signals);
  Drain(config.limits, server.get(), &agent);
  batcher.Stop();
  std::cout << "omnid-server: stopped" << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Options opt;
  omnid::ServerConfig config;
  if (int rc = LoadConfig(argc, argv, &config, &opt); rc >= 0) return rc;
  if (opt.check) return Check(config, opt);
  // Signals are taken by one thread with sigwait; every other thread has them blocked.
  sigset_t signals;
  sigemptyset(&signals);
  for (int sig : {SIGTERM, SIGINT, SIGHUP}) sigaddset(&signals, sig);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  return Serve(config, opt, signals);
}
