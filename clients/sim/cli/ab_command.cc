// omnid-sim ab: many robots run episodes under an experiment and report each outcome.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <mutex>
#include <nlohmann/json.hpp>

#include "omnid/sim/ab.h"
#include "omnid/sim/pictures.h"
#include "options.h"

namespace omnid::sim::cli {
namespace {
using nlohmann::json;

struct AbFlags {
  EnvFlags env;
  ConnectionFlags connection;
  AsyncFlags async;
  std::string server, experiment, json_path, png = "ab.png", robot_prefix = "ab-robot";
  int robots = 16;
  int episodes = 10;
  int window = 40;
};

// Reports each finished episode's outcome to the experiment and keeps the timeline.
class OutcomeReporter final : public EpisodeObserver {
 public:
  OutcomeReporter(client::PolicyClient* c, std::string experiment,
                  std::shared_ptr<EpisodeArmLog> log)
      : client_(c), experiment_(std::move(experiment)), log_(std::move(log)) {}
  bool WantsImages(int) const override { return false; }
  void OnStep(int, const ObservationFrame&, const Action&, const TabletopEnv&) override {}
  void OnEnd(int, const EpisodeResult& r) override {
    EpisodeArmLog::Entry e;
    if (!log_->Find(r.seed, &e)) return;  // the episode never got a chunk
    v1::ReportOutcomeRequest req;
    req.set_experiment(experiment_);
    req.set_robot_id(e.robot_id);
    req.set_episode_id(e.episode_id);
    req.set_success(r.success);
    req.set_reward(r.success ? 1.0f : 0.0f);
    (*req.mutable_metrics())["length"] = r.length;
    v1::ReportOutcomeResponse resp;
    grpc::Status s = client_->ReportOutcome(req, &resp);
    std::lock_guard<std::mutex> lock(mu_);
    if (!s.ok()) {
      ++failed_reports_;
      last_error_ = s.error_message();
      return;
    }
    events_.push_back({e.arm, r.success});
  }
  std::vector<AbEvent> events() {
    std::lock_guard<std::mutex> lock(mu_);
    return events_;
  }
  int failed_reports() const { return failed_reports_; }
  const std::string& last_error() const { return last_error_; }

 private:
  client::PolicyClient* client_;
  std::string experiment_;
  std::shared_ptr<EpisodeArmLog> log_;
  std::mutex mu_;
  std::vector<AbEvent> events_;
  int failed_reports_ = 0;
  std::string last_error_;
};

// Prints the arms' table and returns them as JSON (names in `arms`).
json PrintArms(const v1::ExperimentReport& report, std::vector<std::string>* arms) {
  json out = json::object();
  std::cout << "experiment " << report.name() << " (" << report.mode() << ", policy "
            << report.policy() << ", control " << report.control_arm() << ")\n";
  std::cout << "arm            episodes  success  Wilson 95%       traffic  p-value  p50 ms\n";
  for (const auto& arm : report.arms()) {
    arms->push_back(arm.name());
    std::printf("%-14s %8lld  %6.3f  [%5.3f, %5.3f]  %6.3f  %7.4f  %6.1f\n", arm.name().c_str(),
                static_cast<long long>(arm.episodes()), arm.success_rate(), arm.ci95_low(),
                arm.ci95_high(), arm.traffic_share(), arm.p_value_vs_control(),
                arm.latency_p50_ms());
    out[arm.name()] = {{"episodes", arm.episodes()},
                       {"successes", arm.successes()},
                       {"success_rate", arm.success_rate()},
                       {"ci95", {arm.ci95_low(), arm.ci95_high()}},
                       {"traffic_share", arm.traffic_share()},
                       {"p_value_vs_control", arm.p_value_vs_control()},
                       {"latency_p50_ms", arm.latency_p50_ms()}};
  }
  return out;
}

int Ab(const AbFlags& f) {
  if (f.server.empty() || f.experiment.empty())
    throw std::invalid_argument("ab needs --server HOST:PORT and --experiment E");
  ServerSourceOptions server;
  server.target = f.server;
  server.connection = ToConnection(f.connection);
  server.experiment = f.experiment;
  client::PolicyClient c(server.target, 30.0, server.connection);
  v1::ExperimentReport before;
  if (grpc::Status s = c.GetExperiment(server.experiment, &before); !s.ok())
    throw std::invalid_argument("experiment " + server.experiment + ": " + s.error_message());
  server.policy = before.policy();
  server.robot_id = f.robot_prefix;
  server.arm_log = std::make_shared<EpisodeArmLog>();
  std::string error;
  ServerPolicyFacts facts;
  auto factory = MakeServerSourceFactory(server, &error, &facts);
  if (!factory) throw std::invalid_argument(error);
  EnvConfig env = ToEnvConfig(f.env);
  AskedFor(facts, &env);
  RolloutOptions opt;
  opt.episodes = f.episodes;
  opt.parallel = f.robots;
  opt.seed = f.env.seed;
  opt.n_obs_steps = facts.n_obs_steps;
  opt.progress = !f.env.quiet;
  ApplyAsync(f.async, &opt);
  OutcomeReporter reporter(&c, server.experiment, server.arm_log);
  const RolloutSummary s = RunRollouts(env, factory, opt, &reporter);
  ReportFirstError(s);
  if (reporter.failed_reports() > 0)
    std::cerr << "omnid-sim: " << reporter.failed_reports()
              << " reports failed: " << reporter.last_error() << "\n";
  v1::ExperimentReport report;
  if (grpc::Status st = c.GetExperiment(server.experiment, &report); !st.ok())
    throw std::runtime_error(st.error_message());
  std::vector<std::string> arms;
  const json arms_json = PrintArms(report, &arms);
  const auto events = reporter.events();
  const std::string title = report.name() + " on " + f.env.task + " (" + f.env.variant + "), " +
                            std::to_string(opt.parallel) + " robots";
  if (!WritePng(f.png, PlotAb(events, arms, f.window, title)))
    throw std::runtime_error("cannot write " + f.png);
  json timeline = json::array();
  for (const auto& e : events) timeline.push_back({{"arm", e.arm}, {"success", e.success}});
  const json out = {
      {"experiment", report.name()}, {"mode", report.mode()}, {"episodes", s.episodes.size()},
      {"reported", events.size()},   {"arms", arms_json},     {"png", f.png},
      {"timeline", timeline}};
  if (!f.json_path.empty()) std::ofstream(f.json_path) << out.dump(2) << "\n";
  std::cout << "picture: " << f.png << std::endl;
  return 0;
}

}  // namespace

void AddAb(CLI::App* app, Command* run) {
  auto f = std::make_shared<AbFlags>();
  CLI::App* sub = app->add_subcommand(
      "ab", "Many robots run episodes under an experiment and report each outcome");
  AddEnvFlags(sub, &f->env);
  AddConnectionFlags(sub, &f->connection);
  AddAsyncFlags(sub, &f->async);
  sub->add_option("--server", f->server, "HOST:PORT of omnid-server");
  sub->add_option("--experiment", f->experiment, "the experiment");
  sub->add_option("--robots", f->robots, "robots at once")
      ->check(Integer(1))
      ->capture_default_str();
  sub->add_option("--episodes", f->episodes, "episodes in all")
      ->check(Integer(1))
      ->capture_default_str();
  sub->add_option("--json", f->json_path, "FILE.json");
  sub->add_option("--png", f->png, "FILE.png")->capture_default_str();
  sub->add_option("--window", f->window, "traffic-share window (episodes)")
      ->check(Integer(1))
      ->capture_default_str();
  sub->add_option("--robot-prefix", f->robot_prefix, "robot ids are PREFIX-<i>")
      ->capture_default_str();
  OnChosen<AbFlags>(sub, run, f, Ab);
}

}  // namespace omnid::sim::cli
