// omnid-cli: health, list, describe, predict (and experiment reports) from the shell.
// Output is JSON on stdout; errors go to stderr with the server's status code, exit code 1.
#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "cli.h"
#include "observation_json.h"
#include "policy_client.h"

namespace {

using omnid::client::PolicyClient;
namespace v1 = omnid::v1;

const char* CodeName(grpc::StatusCode c) {
  static const char* kNames[] = {"OK",
                                 "CANCELLED",
                                 "UNKNOWN",
                                 "INVALID_ARGUMENT",
                                 "DEADLINE_EXCEEDED",
                                 "NOT_FOUND",
                                 "ALREADY_EXISTS",
                                 "PERMISSION_DENIED",
                                 "RESOURCE_EXHAUSTED",
                                 "FAILED_PRECONDITION",
                                 "ABORTED",
                                 "OUT_OF_RANGE",
                                 "UNIMPLEMENTED",
                                 "INTERNAL",
                                 "UNAVAILABLE",
                                 "DATA_LOSS",
                                 "UNAUTHENTICATED"};
  const int i = int(c);
  return i >= 0 && i < int(sizeof(kNames) / sizeof(kNames[0])) ? kNames[i] : "UNKNOWN";
}

// Whether the call went out without TLS (for the hint a plaintext client at a TLS port needs).
bool g_plaintext = true;

int Fail(const std::string& what, const grpc::Status& s) {
  std::cerr << "omnid-cli: " << what << " failed: " << CodeName(s.error_code()) << ": "
            << s.error_message() << "\n";
  if (s.error_code() == grpc::StatusCode::UNAVAILABLE && g_plaintext)
    std::cerr << "omnid-cli: (a server with TLS closes a plaintext connection like this: if it "
                 "uses TLS, pass --ca CA.pem, and --server-name if its certificate names another "
                 "host; docs/hardening.md)\n";
  return 1;
}

std::string ToJson(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::util::JsonPrintOptions opts;
  opts.add_whitespace = true;
  opts.preserve_proto_field_names = true;
  opts.always_print_primitive_fields = true;
  (void)google::protobuf::util::MessageToJsonString(m, &out, opts);
  return out;
}

std::vector<std::string> Split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, sep)) out.push_back(item);
  return out;
}

std::pair<std::string, std::string> KeyValue(const std::string& s, const std::string& flag) {
  const auto eq = s.find('=');
  if (eq == std::string::npos) {
    std::cerr << "omnid-cli: " << flag << " expects NAME=VALUE, got '" << s << "'\n";
    std::exit(2);
  }
  return {s.substr(0, eq), s.substr(eq + 1)};
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, size_t(q * double(v.size() - 1) + 0.5));
  return v[i];
}

struct PredictArgs {
  std::string policy, obs, proprio, weights, profile, sampler, composition, experiment, robot,
      episode;
  std::vector<std::string> images, depths, intrinsics;
  uint64_t seed = 0;
  bool has_seed = false;
  int repeat = 1;
};

// The observations of the options: --obs's JSON into `req`, the single-observation options
// into `single`. Returns an exit status on a bad option (2), or -1.
int ReadObservations(const PredictArgs& a, v1::PredictRequest* req, v1::Observation* single,
                     bool* have_single) {
  if (!a.obs.empty()) {
    std::ifstream f(a.obs);
    if (!f) {
      std::cerr << "omnid-cli: cannot read " << a.obs << "\n";
      return 2;
    }
    std::stringstream ss;
    ss << f.rdbuf();
    const std::string base = std::filesystem::path(a.obs).parent_path().string();
    if (auto e = omnid::client::ObservationsFromJson(ss.str(), base, req); !e.empty()) {
      std::cerr << "omnid-cli: " << a.obs << ": " << e << "\n";
      return 2;
    }
  }
  if (!a.proprio.empty()) {
    for (const auto& v : Split(a.proprio, ',')) single->add_proprio(std::stof(v));
    *have_single = true;
  }
  for (const bool depth : {false, true}) {
    for (const std::string& spec : depth ? a.depths : a.images) {
      auto [cam, file] = KeyValue(spec, depth ? "--depth" : "--image");
      auto& view = (*single->mutable_views())[cam];
      const std::string e = depth ? omnid::client::DepthFromFile(file, view.mutable_depth())
                                  : omnid::client::ImageFromFile(file, view.mutable_rgb());
      if (!e.empty()) {
        std::cerr << "omnid-cli: " << e << "\n";
        return 2;
      }
      *have_single = true;
    }
  }
  for (const std::string& spec : a.intrinsics) {
    auto [cam, vals] = KeyValue(spec, "--intrinsics");
    const auto k = Split(vals, ',');
    if (k.size() != 4) {
      std::cerr << "omnid-cli: --intrinsics expects CAM=fx,fy,cx,cy\n";
      return 2;
    }
    auto* in = (*single->mutable_views())[cam].mutable_intrinsics();
    in->set_fx(std::stof(k[0]));
    in->set_fy(std::stof(k[1]));
    in->set_cx(std::stof(k[2]));
    in->set_cy(std::stof(k[3]));
  }
  return -1;
}

// --sampler and --composition into `req`; returns 2 on a bad value, or -1.
int ReadSampler(const PredictArgs& a, v1::PredictRequest* req) {
  if (!a.sampler.empty()) {
    const auto parts = Split(a.sampler, ':');
    req->mutable_sampler()->set_kind(parts[0]);
    for (size_t i = 1; i < parts.size(); ++i) {
      if (parts[i] == "euler" || parts[i] == "heun")
        req->mutable_sampler()->set_method(parts[i]);
      else if (parts[i].find(',') != std::string::npos)
        for (const auto& v : Split(parts[i], ',')) req->mutable_sampler()->add_sigmas(std::stof(v));
      else
        req->mutable_sampler()->set_steps(uint32_t(std::stoul(parts[i])));
    }
  }
  if (!a.composition.empty()) {
    const std::string& m = a.composition;
    v1::CompositionMode mode = v1::COMPOSITION_MODE_CONVEX;
    if (m != "convex" && m != "linear" && m != "l2") {
      std::cerr << "omnid-cli: --composition expects convex, linear or l2\n";
      return 2;
    }
    v1::CompositionMode_Parse("COMPOSITION_MODE_" + std::string(m == "l2"       ? "L2"
                                                                : m == "linear" ? "LINEAR"
                                                                                : "CONVEX"),
                              &mode);
    req->set_composition(mode);
  }
  return -1;
}

// Builds the request from the options; returns an exit status on a bad option (2), or -1.
int BuildRequest(const PredictArgs& a, v1::PredictRequest* req, v1::Observation* single,
                 bool* have_single) {
  req->set_policy(a.policy);
  if (const int rc = ReadObservations(a, req, single, have_single); rc >= 0) return rc;
  if (!a.weights.empty())
    for (const auto& kv : Split(a.weights, ',')) {
      auto [name, w] = KeyValue(kv, "--weights");
      (*req->mutable_weights())[name] = std::stof(w);
    }
  req->set_profile(a.profile);
  if (const int rc = ReadSampler(a, req); rc >= 0) return rc;
  if (a.has_seed) req->set_seed(a.seed);
  req->set_experiment(a.experiment);
  req->set_robot_id(a.robot);
  req->set_episode_id(a.episode);
  return -1;
}

int Predict(PolicyClient& client, const PredictArgs& args) {
  v1::PredictRequest req;
  v1::Observation single;
  bool have_single = false;
  if (const int rc = BuildRequest(args, &req, &single, &have_single); rc >= 0) return rc;
  const std::string& policy = args.policy;
  const int repeat = std::max(1, args.repeat);
  if (have_single) {
    // A single observation on the command line fills the policy's whole history.
    v1::PolicyDescription d;
    if (auto s = client.Describe(policy, &d); !s.ok()) return Fail("describe", s);
    for (uint32_t i = 0; i < std::max<uint32_t>(1, d.n_obs_steps()); ++i)
      *req.add_observations() = single;
  }
  v1::PredictResponse resp;
  std::vector<double> latencies_ms;
  for (int r = 0; r < repeat; ++r) {
    resp.Clear();
    const auto t0 = std::chrono::steady_clock::now();
    grpc::Status s = client.Predict(req, &resp);
    latencies_ms.push_back(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    if (!s.ok()) return Fail("predict", s);
  }
  nlohmann::json out;
  std::vector<std::vector<float>> rows;
  for (uint32_t h = 0; h < resp.horizon(); ++h) {
    rows.emplace_back(resp.actions().begin() + h * resp.action_dim(),
                      resp.actions().begin() + (h + 1) * resp.action_dim());
  }
  out["actions"] = rows;
  out["n_action_steps"] = resp.n_action_steps();
  out["dt"] = resp.dt();
  out["applied_weights"] =
      std::map<std::string, float>(resp.applied_weights().begin(), resp.applied_weights().end());
  out["weight_source"] = resp.weight_source();
  out["skipped_experts"] =
      std::vector<std::string>(resp.skipped_experts().begin(), resp.skipped_experts().end());
  out["experiment"] = resp.experiment();
  out["arm"] = resp.arm();
  out["seed"] = resp.seed();
  out["timings_us"] = {{"queue", resp.timings().queue_us()},
                       {"preprocess", resp.timings().preprocess_us()},
                       {"encode", resp.timings().encode_us()},
                       {"denoise", resp.timings().denoise_us()},
                       {"total", resp.timings().total_us()}};
  if (repeat > 1) {
    out["client_latency_ms"] = {{"requests", repeat},
                                {"p50", Percentile(latencies_ms, 0.50)},
                                {"p95", Percentile(latencies_ms, 0.95)},
                                {"p99", Percentile(latencies_ms, 0.99)}};
  }
  std::cout << out.dump(2) << "\n";
  return 0;
}

// Asks for the health status, waiting up to wait_s seconds for SERVING (< 0: ask once).
int Health(PolicyClient& client, double wait_s) {
  const auto give_up = std::chrono::steady_clock::now() +
                       std::chrono::milliseconds(int64_t(std::max(0.0, wait_s) * 1000));
  std::string status;
  grpc::Status s;
  while (true) {
    s = client.Health(&status);
    if ((s.ok() && status == "SERVING") || std::chrono::steady_clock::now() >= give_up) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  if (!s.ok()) return Fail("health", s);
  std::cout << status << "\n";
  return status == "SERVING" ? 0 : 1;
}

void AddConnectionOptions(CLI::App* app, std::string* server, double* timeout,
                          omnid::client::ConnectionOptions* conn) {
  app->add_option("--server", *server, "HOST:PORT of omnid-server (default 127.0.0.1:50051)");
  app->add_option("--timeout", *timeout, "seconds per call (default 30)");
  app->add_option("--ca", conn->ca_file, "TLS: the CA certificate to trust (PEM)");
  app->add_option("--cert", conn->cert_file, "mTLS: this client's certificate (PEM)");
  app->add_option("--key", conn->key_file, "mTLS: this client's private key (PEM)");
  app->add_option("--server-name", conn->server_name,
                  "TLS: the name to check the server's certificate against (default: the host)");
  app->add_option("--token", conn->token, "bearer token (or the OMNID_TOKEN environment variable)")
      ->envname("OMNID_TOKEN");
}

void AddPredictOptions(CLI::App* p, PredictArgs* a) {
  p->add_option("policy", a->policy, "the policy")->required();
  p->add_option("--obs", a->obs, "observations as JSON (clients/cpp/observation_json.h)");
  p->add_option("--proprio", a->proprio, "v1,v2,...: proprioception for a single observation");
  p->add_option("--image", a->images, "CAM=FILE: an RGB image (PNG/JPEG) for camera CAM");
  p->add_option("--depth", a->depths, "CAM=FILE: a 16-bit PNG depth image (mm) for camera CAM");
  p->add_option("--intrinsics", a->intrinsics, "CAM=fx,fy,cx,cy");
  p->add_option("--weights", a->weights, "a=0.3,b=0.7: per-expert weights");
  p->add_option("--profile", a->profile, "a named weight profile");
  p->add_option("--sampler", a->sampler,
                "KIND[:STEPS][:euler|heun][:SIGMAS], e.g. ddim:10, consistency:3");
  p->add_option("--composition", a->composition, "convex, linear or l2");
  p->add_option("--seed", a->seed, "seed (same request + seed = same chunk)")
      ->each([a](const std::string&) { a->has_seed = true; });
  p->add_option("--experiment", a->experiment, "join an A/B experiment");
  p->add_option("--robot", a->robot, "robot id");
  p->add_option("--episode", a->episode, "episode id");
  p->add_option("--repeat", a->repeat, "send N times and print latency percentiles");
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "omnid-cli: health, list, describe, predict and experiment reports from the shell (JSON on "
      "stdout)"};
  std::string server = "127.0.0.1:50051", name;
  double timeout = 30;
  omnid::client::ConnectionOptions conn;
  AddConnectionOptions(&app, &server, &timeout, &conn);
  app.require_subcommand(1);
  CLI::App* health = app.add_subcommand("health", "the server's health status");
  double wait_s = -1;
  health
      ->add_option("--wait", wait_s,
                   "wait up to this many seconds for SERVING (after warm-up; default: ask once)")
      ->expected(0, 1)
      ->default_str("60");
  CLI::App* list = app.add_subcommand("list", "the policies it serves");
  CLI::App* describe =
      app.add_subcommand("describe", "experts, inputs, defaults and sampler of a policy");
  describe->add_option("policy", name, "the policy")->required();
  CLI::App* predict = app.add_subcommand("predict", "one action chunk");
  PredictArgs pa;
  AddPredictOptions(predict, &pa);
  CLI::App* experiment = app.add_subcommand("experiment", "an experiment's per-arm report");
  experiment->add_option("name", name, "the experiment")->required();
  CLI::App* reload =
      app.add_subcommand("reload", "reread policies, models and experiments (admin scope)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return omnid::cli::Exit(app, e, "omnid-cli");
  }
  PolicyClient client(server, timeout, conn);
  g_plaintext = conn.ca_file.empty();
  if (health->parsed()) return Health(client, health->count("--wait") && wait_s < 0 ? 60 : wait_s);
  if (list->parsed()) {
    std::vector<std::string> policies;
    if (auto s = client.ListPolicies(&policies); !s.ok()) return Fail("list", s);
    for (const auto& p : policies) std::cout << p << "\n";
    return 0;
  }
  if (describe->parsed()) {
    v1::PolicyDescription d;
    if (auto s = client.Describe(name, &d); !s.ok()) return Fail("describe", s);
    std::cout << ToJson(d) << "\n";
    return 0;
  }
  if (predict->parsed()) return Predict(client, pa);
  if (reload->parsed()) {
    uint64_t generation = 0;
    if (auto s = client.Reload(&generation); !s.ok()) return Fail("reload", s);
    std::cout << "{\"generation\": " << generation << "}\n";
    return 0;
  }
  v1::ExperimentReport r;
  if (auto s = client.GetExperiment(name, &r); !s.ok()) return Fail("experiment", s);
  std::cout << ToJson(r) << "\n";
  return 0;
}
