// omnid-server: loads the policies named in server.yaml and serves omnid.v1.PolicyService,
// grpc.health.v1.Health and server reflection over gRPC, and Prometheus text at /metrics.
// SIGTERM (or SIGINT) stops accepting calls, lets in-flight calls finish and exits 0.
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <signal.h>

#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <unistd.h>

#include "config/server_config.h"
#include "engine/engine.h"
#include "engine/policy.h"
#include "experiment/experiment.h"
#include "metrics/metrics.h"
#include "service/policy_service.h"

namespace {

void Usage() {
  std::cerr << "usage: omnid-server --config FILE [--listen HOST:PORT] [--metrics-listen HOST:PORT]\n"
               "                    [--no-batching] [--max-batch N]\n"
               "  --listen          gRPC address (overrides server.yaml's listen; port 0 picks one)\n"
               "  --metrics-listen  Prometheus /metrics address (overrides metrics_listen; '' disables)\n"
               "  --no-batching     one request at a time (batching.enabled: false), the baseline\n"
               "  --max-batch N     overrides batching.max_batch\n";
}

// The folder of this executable, to find plugins built beside it (build/bin -> build/plugins).
std::string ExeDir() {
  std::error_code ec;
  auto p = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::string(".") : p.parent_path().string();
}

}  // namespace

int main(int argc, char** argv) {
  std::string config_path, listen, metrics_listen;
  bool listen_set = false, metrics_set = false, no_batching = false;
  int max_batch = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char* flag) -> std::string {
      if (i + 1 >= argc) {
        std::cerr << "omnid-server: " << flag << " needs a value\n";
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--config") config_path = value("--config");
    else if (a == "--listen") listen = value("--listen"), listen_set = true;
    else if (a == "--metrics-listen") metrics_listen = value("--metrics-listen"), metrics_set = true;
    else if (a == "--no-batching") no_batching = true;
    else if (a == "--max-batch") max_batch = std::atoi(value("--max-batch").c_str());
    else if (a == "--help" || a == "-h") return Usage(), 0;
    else {
      std::cerr << "omnid-server: unknown argument '" << a << "'\n";
      Usage();
      return 2;
    }
  }
  if (config_path.empty()) {
    Usage();
    return 2;
  }

  omnid::ServerConfig config;
  if (omnid::Status s = omnid::LoadServerConfig(config_path, &config); !s.ok()) {
    std::cerr << "omnid-server: bad configuration: " << s.message() << "\n";
    return 2;
  }
  if (listen_set) config.listen = listen;
  if (metrics_set) config.metrics_listen = metrics_listen;
  if (no_batching) config.batching.enabled = false;
  if (max_batch > 0) config.batching.max_batch = max_batch;
  config.plugin_dirs.push_back((std::filesystem::path(ExeDir()) / ".." / "plugins").lexically_normal().string());

  // Signals are taken by one thread with sigwait; every other thread has them blocked.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  omnid::Metrics metrics;
  int metrics_port = -1;
  try {
    metrics_port = metrics.Serve(config.metrics_listen);
  } catch (const std::exception& e) {
    std::cerr << "omnid-server: cannot serve metrics on " << config.metrics_listen << ": " << e.what() << "\n";
    return 1;
  }
  omnid::Engine engine(config.batching, config.limits, config.threads, &metrics);
  omnid::PolicyService service(&engine);

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort(config.listen, grpc::InsecureServerCredentials(), &port);
  // The transport accepts somewhat more than the limit so oversized requests get a clear
  // INVALID_ARGUMENT from the engine rather than a bare transport error.
  const long long transport_max = std::min<long long>(config.limits.max_request_bytes * 2 + (1 << 20), INT32_MAX);
  builder.SetMaxReceiveMessageSize(int(transport_max));
  builder.RegisterService(&service);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (server == nullptr || port == 0) {
    std::cerr << "omnid-server: cannot listen on " << config.listen << "\n";
    return 1;
  }
  auto* health = server->GetHealthCheckService();
  const std::string service_name = omnid::v1::PolicyService::service_full_name();
  health->SetServingStatus(false);
  health->SetServingStatus(service_name, false);
  const std::string host = config.listen.substr(0, config.listen.rfind(':'));
  std::cout << "omnid-server: listening on " << host << ":" << port;
  if (metrics_port > 0) std::cout << ", metrics on " << config.metrics_listen.substr(0, config.metrics_listen.rfind(':')) << ":" << metrics_port;
  std::cout << std::endl;

  std::map<std::string, std::shared_ptr<omnid::Policy>> policies;
  for (const auto& pc : config.policies) {
    std::shared_ptr<omnid::Policy> p;
    if (omnid::Status s = omnid::Policy::Load(pc, config.plugin_dirs, &p); !s.ok()) {
      std::cerr << "omnid-server: cannot load policy from " << pc.file << ": " << s.message() << "\n";
      server->Shutdown(std::chrono::system_clock::now());
      engine.Stop();
      return 1;
    }
    std::cout << "omnid-server: loaded policy '" << p->name() << "' (" << p->num_experts() << " experts)" << std::endl;
    policies[p->name()] = std::move(p);
  }
  std::unique_ptr<omnid::ExperimentRegistry> experiments;
  if (omnid::Status s = omnid::ExperimentRegistry::Create(config.experiment_files, config.outcomes_db, policies,
                                                          &metrics, &experiments);
      !s.ok()) {
    std::cerr << "omnid-server: cannot load experiments: " << s.message() << "\n";
    server->Shutdown(std::chrono::system_clock::now());
    engine.Stop();
    return 1;
  }
  if (!config.experiment_files.empty()) {
    omnid::ExperimentRegistry* reg = experiments.get();
    engine.SetArmResolver([reg](const omnid::Policy& p, const omnid::v1::PredictRequest& r, bool* in_arm,
                                std::vector<float>* w, std::string* e, std::string* a) {
      return reg->ResolveArm(p, r, in_arm, w, e, a);
    });
    omnid::ExperimentHandlers h;
    h.report = [reg](const auto& r, auto* out) { return reg->ReportOutcome(r, out); };
    h.get = [reg](const auto& r, auto* out) { return reg->GetExperiment(r, out); };
    h.latency = [reg](const std::string& e, const std::string& a, double ms) { reg->RecordLatency(e, a, ms); };
    service.SetExperimentHandlers(std::move(h));
    std::cout << "omnid-server: " << config.experiment_files.size() << " experiments, outcomes in "
              << (config.outcomes_db.empty() ? std::string("memory") : config.outcomes_db) << std::endl;
  }
  metrics.PoliciesLoaded(int(policies.size()));
  engine.SetPolicies(std::move(policies));
  health->SetServingStatus(service_name, true);
  health->SetServingStatus(true);
  std::cout << "omnid-server: serving" << std::endl;

  int sig = 0;
  sigwait(&signals, &sig);
  std::cout << "omnid-server: signal " << sig << ", draining" << std::endl;
  health->SetServingStatus(false);
  const auto drain = std::chrono::system_clock::now() +
                     std::chrono::milliseconds(int64_t(config.limits.drain_timeout_s * 1000));
  server->Shutdown(drain);
  engine.Stop();
  std::cout << "omnid-server: stopped" << std::endl;
  return 0;
}
