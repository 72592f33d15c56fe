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
#include <vector>

#include "observation_json.h"
#include "policy_client.h"

namespace {

using omnid::client::PolicyClient;
namespace v1 = omnid::v1;

const char* kUsage = R"(usage: omnid-cli [--server HOST:PORT] [--timeout S] COMMAND ...
commands:
  health                       the server's health status
  list                         the policies it serves
  describe POLICY              experts, inputs, defaults and sampler of a policy
  predict POLICY [options]     one action chunk
      --obs FILE.json          observations (see clients/cpp/observation_json.h)
      --proprio v1,v2,...      proprioception for a single observation
      --image CAM=FILE         an RGB image (PNG/JPEG) for camera CAM
      --depth CAM=FILE         a 16-bit PNG depth image (mm) for camera CAM
      --intrinsics CAM=fx,fy,cx,cy
      --weights a=0.3,b=0.7    per-expert weights
      --profile NAME           a named weight profile
      --sampler KIND[:STEPS]   ddpm or ddim, e.g. ddim:10
      --composition MODE       convex, linear or l2
      --seed N                 seed (same request + seed = same chunk)
      --experiment NAME        join an A/B experiment
      --robot ID --episode ID
      --repeat N               send N times and print latency percentiles
  experiment NAME              an experiment's per-arm report
)";

int Fail(const std::string& what, const grpc::Status& s) {
  std::cerr << "omnid-cli: " << what << " failed: " << s.error_code() << " " << s.error_message()
            << "\n";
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

int Predict(PolicyClient& client, const std::string& policy, const std::vector<std::string>& args) {
  v1::PredictRequest req;
  req.set_policy(policy);
  v1::Observation single;
  bool have_single = false;
  int repeat = 1;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= args.size()) {
        std::cerr << "omnid-cli: " << a << " needs a value\n";
        std::exit(2);
      }
      return args[++i];
    };
    if (a == "--obs") {
      const std::string path = value();
      std::ifstream f(path);
      if (!f) {
        std::cerr << "omnid-cli: cannot read " << path << "\n";
        return 2;
      }
      std::stringstream ss;
      ss << f.rdbuf();
      const std::string base = std::filesystem::path(path).parent_path().string();
      if (auto e = omnid::client::ObservationsFromJson(ss.str(), base, &req); !e.empty()) {
        std::cerr << "omnid-cli: " << path << ": " << e << "\n";
        return 2;
      }
    } else if (a == "--proprio") {
      for (const auto& v : Split(value(), ',')) single.add_proprio(std::stof(v));
      have_single = true;
    } else if (a == "--image" || a == "--depth") {
      const bool depth = a == "--depth";
      auto [cam, file] = KeyValue(value(), a);
      auto& view = (*single.mutable_views())[cam];
      const std::string e = depth ? omnid::client::DepthFromFile(file, view.mutable_depth())
                                  : omnid::client::ImageFromFile(file, view.mutable_rgb());
      if (!e.empty()) {
        std::cerr << "omnid-cli: " << e << "\n";
        return 2;
      }
      have_single = true;
    } else if (a == "--intrinsics") {
      auto [cam, vals] = KeyValue(value(), a);
      const auto k = Split(vals, ',');
      if (k.size() != 4) {
        std::cerr << "omnid-cli: --intrinsics expects CAM=fx,fy,cx,cy\n";
        return 2;
      }
      auto* in = (*single.mutable_views())[cam].mutable_intrinsics();
      in->set_fx(std::stof(k[0]));
      in->set_fy(std::stof(k[1]));
      in->set_cx(std::stof(k[2]));
      in->set_cy(std::stof(k[3]));
    } else if (a == "--weights") {
      for (const auto& kv : Split(value(), ',')) {
        auto [name, w] = KeyValue(kv, "--weights");
        (*req.mutable_weights())[name] = std::stof(w);
      }
    } else if (a == "--profile") {
      req.set_profile(value());
    } else if (a == "--sampler") {
      const auto parts = Split(value(), ':');
      req.mutable_sampler()->set_kind(parts[0]);
      if (parts.size() > 1) req.mutable_sampler()->set_steps(uint32_t(std::stoul(parts[1])));
    } else if (a == "--composition") {
      const std::string m = value();
      v1::CompositionMode mode;
      if (!v1::CompositionMode_Parse("COMPOSITION_MODE_" + std::string(m == "l2"       ? "L2"
                                                                       : m == "linear" ? "LINEAR"
                                                                       : m == "convex" ? "CONVEX"
                                                                                       : m),
                                     &mode)) {
        std::cerr << "omnid-cli: --composition expects convex, linear or l2\n";
        return 2;
      }
      req.set_composition(mode);
    } else if (a == "--seed") {
      req.set_seed(std::stoull(value()));
    } else if (a == "--experiment") {
      req.set_experiment(value());
    } else if (a == "--robot") {
      req.set_robot_id(value());
    } else if (a == "--episode") {
      req.set_episode_id(value());
    } else if (a == "--repeat") {
      repeat = std::max(1, std::stoi(value()));
    } else {
      std::cerr << "omnid-cli: unknown predict option '" << a << "'\n" << kUsage;
      return 2;
    }
  }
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

}  // namespace

int main(int argc, char** argv) {
  std::string server = "127.0.0.1:50051";
  double timeout = 30;
  std::vector<std::string> rest;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--server" && i + 1 < argc) {
      server = argv[++i];
    } else if (a == "--timeout" && i + 1 < argc) {
      timeout = std::stod(argv[++i]);
    } else if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      return 0;
    } else {
      rest.push_back(a);
    }
  }
  if (rest.empty()) {
    std::cerr << kUsage;
    return 2;
  }
  PolicyClient client(server, timeout);
  const std::string cmd = rest[0];
  if (cmd == "health") {
    std::string status;
    if (auto s = client.Health(&status); !s.ok()) return Fail("health", s);
    std::cout << status << "\n";
    return status == "SERVING" ? 0 : 1;
  }
  if (cmd == "list") {
    std::vector<std::string> policies;
    if (auto s = client.ListPolicies(&policies); !s.ok()) return Fail("list", s);
    for (const auto& p : policies) std::cout << p << "\n";
    return 0;
  }
  if (cmd == "describe" && rest.size() == 2) {
    v1::PolicyDescription d;
    if (auto s = client.Describe(rest[1], &d); !s.ok()) return Fail("describe", s);
    std::cout << ToJson(d) << "\n";
    return 0;
  }
  if (cmd == "predict" && rest.size() >= 2) {
    return Predict(client, rest[1], std::vector<std::string>(rest.begin() + 2, rest.end()));
  }
  if (cmd == "experiment" && rest.size() == 2) {
    v1::ExperimentReport r;
    if (auto s = client.GetExperiment(rest[1], &r); !s.ok()) return Fail("experiment", s);
    std::cout << ToJson(r) << "\n";
    return 0;
  }
  std::cerr << kUsage;
  return 2;
}
