// omnid-sim rollout: closed-loop evaluation through the oracle or omnid-server.
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "omnid/sim/async.h"
#include "omnid/sim/pictures.h"
#include "omnid/sim/renderer.h"
#include "omnid/sim/scripted_expert.h"
#include "options.h"

namespace omnid::sim::cli {
namespace {
using nlohmann::json;

struct RolloutFlags {
  EnvFlags env;
  ServerFlags server;
  AsyncFlags async;
  std::string json_path, weights, profile, experiment, video, frames;
  bool oracle = false;
  double temporal_ensemble = -1;
  int early_request = 0;
};

// Records the first episode as a video and a frame grid.
class FirstEpisodeRecorder final : public EpisodeObserver {
 public:
  FirstEpisodeRecorder(std::string video, std::string frames) : frames_path_(std::move(frames)) {
    if (!video.empty()) video_ = std::make_unique<VideoRecorder>(video);
  }
  bool WantsImages(int episode) const override { return episode == 0; }
  void OnStep(int episode, const ObservationFrame& frame, const Action&,
              const TabletopEnv&) override {
    if (episode != 0) return;
    cv::Mat img = ComposeViews(frame, 3, true, "t=" + std::to_string(frame.step));
    if (video_ && !video_->Add(img)) video_error_ = true;
    if (!frames_path_.empty()) grid_.push_back(img);
  }
  void OnEnd(int episode, const EpisodeResult&) override {
    if (episode == 0 && video_) video_->Close();
  }
  bool Finish(std::string* error) {
    if (video_error_) {
      *error = "OpenCV could not open the video writer (fourcc mp4v)";
      return false;
    }
    if (frames_path_.empty()) return true;
    std::vector<cv::Mat> rows;
    const int k = 6;
    for (int i = 0; i < k && !grid_.empty(); ++i)
      rows.push_back(grid_[i * (grid_.size() - 1) / (k - 1)]);
    if (!WritePng(frames_path_, StackRows(rows))) {
      *error = "cannot write " + frames_path_;
      return false;
    }
    return true;
  }

 private:
  std::unique_ptr<VideoRecorder> video_;
  std::string frames_path_;
  std::vector<cv::Mat> grid_;
  bool video_error_ = false;
};

// The action source: the oracle, or the server (after describing the policy, which may set the
// history length and what the simulator renders). `name` says which.
struct Source {
  ActionSourceFactory factory;
  std::string name;
  bool needs_images = false;
};

Source MakeSource(const RolloutFlags& f, EnvConfig* env, RolloutOptions* opt) {
  if (f.server.server.empty() == !f.oracle)
    throw std::invalid_argument("rollout needs either --oracle or --server HOST:PORT --policy P");
  if (f.oracle) {
    const TaskKind task = env->task;  // reads privileged state, needs no images
    return {[task](int) { return std::make_unique<ScriptedExpert>(task); }, "oracle", false};
  }
  ServerSourceOptions server = ToServerSource(f.server);
  server.profile = f.profile;
  server.experiment = f.experiment;
  if (server.policy.empty()) throw std::invalid_argument("--server needs --policy P");
  std::string error;
  if (!ParseWeights(f.weights, &server.weights, &error)) throw std::invalid_argument(error);
  ServerPolicyFacts facts;
  Source s{MakeServerSourceFactory(server, &error, &facts), "", facts.needs_images};
  if (!s.factory) throw std::invalid_argument(error);
  if (f.server.n_obs_steps == 0) opt->n_obs_steps = facts.n_obs_steps;
  s.name = "server " + server.target + " policy " + server.policy;
  AskedFor(facts, env);
  return s;
}

json EpisodeJson(const EpisodeResult& e, bool asynchronous) {
  json j = {{"index", e.index},
            {"seed", e.seed},
            {"success", e.success},
            {"subgoal", e.subgoal},
            {"length", e.length}};
  if (!e.error.empty()) j["error"] = e.error;
  if (asynchronous) {
    j["latency_steps"] = e.latency_steps;
    j["boundary_jerk_m"] = e.boundary_jerk;
    j["within_jerk_m"] = e.within_jerk;
    j["switches"] = e.switches;
    j["starved_steps"] = e.starved_steps;
  }
  if (!e.weight_sum.empty()) {
    json w = json::object();
    for (const auto& [name, sum] : e.weight_sum)
      w[name] = sum / std::max<size_t>(1, e.latency_ms.size());
    j["mean_weights"] = w;
  }
  return j;
}

json Report(const RolloutFlags& f, const EnvConfig& env, const RolloutOptions& opt,
            const RolloutSummary& s, const std::string& source, const std::string& backend) {
  json episodes = json::array();
  for (const auto& e : s.episodes) episodes.push_back(EpisodeJson(e, opt.latency.asynchronous()));
  return {{"task", TaskName(env.task)},
          {"variant", VariantName(env.variant)},
          {"source", source},
          {"sampler", !f.server.sampler.empty() ? f.server.sampler
                      : f.oracle                ? std::string("none")
                                                : std::string("policy default")},
          {"seed", opt.seed},
          {"episodes", static_cast<int>(s.episodes.size())},
          {"successes", s.successes},
          {"success_rate", s.success_rate},
          {"success_rate_wilson95", {s.wilson_low, s.wilson_high}},
          {"subgoal", SubgoalName(env.task)},
          {"subgoals", s.subgoals},
          {"subgoal_rate_wilson95", {s.subgoal_wilson_low, s.subgoal_wilson_high}},
          {"mean_episode_length", s.mean_length},
          {"latency_ms",
           {{"p50", s.latency_p50_ms}, {"p95", s.latency_p95_ms}, {"p99", s.latency_p99_ms}}},
          {"requests", s.requests},
          {"mean_applied_weights", s.mean_weights},
          {"errors", s.failed_with_error},
          {"n_obs_steps", opt.n_obs_steps},
          {"n_action_steps", opt.n_action_steps},
          {"temporal_ensemble_k", opt.temporal_ensemble_k},
          {"early_request", opt.early_request},
          {"latency", LatencyName(opt.latency)},
          {"async", AsyncStrategyName(opt.async)},
          {"mean_latency_steps", s.mean_latency_steps},
          {"mean_boundary_jerk_m", s.mean_boundary_jerk},
          {"mean_within_jerk_m", s.mean_within_jerk},
          {"mean_starved_steps", s.mean_starved_steps},
          {"parallel", opt.parallel},
          {"gl_backend", backend},
          {"per_episode", episodes}};
}

int Rollout(const RolloutFlags& f) {
  EnvConfig env = ToEnvConfig(f.env);
  RolloutOptions opt;
  opt.episodes = f.server.episodes;
  opt.seed = f.env.seed;
  opt.parallel = f.server.parallel;
  opt.n_obs_steps = f.server.n_obs_steps > 0 ? f.server.n_obs_steps : 2;
  opt.n_action_steps = f.server.n_action_steps;
  opt.temporal_ensemble_k = f.temporal_ensemble;
  opt.early_request = f.early_request;
  opt.progress = !f.env.quiet;
  ApplyAsync(f.async, &opt);
  const Source source = MakeSource(f, &env, &opt);

  FirstEpisodeRecorder recorder(f.video, f.frames);
  const bool record = !f.video.empty() || !f.frames.empty();
  const RolloutSummary s = RunRollouts(env, source.factory, opt, record ? &recorder : nullptr);
  ReportFirstError(s);
  std::string error;
  if (record && !recorder.Finish(&error)) throw std::runtime_error(error);
  const json report = Report(f, env, opt, s, source.name,
                             record || source.needs_images ? RenderingBackend() : "none");
  json printed = report;
  printed.erase("per_episode");
  std::cout << printed.dump(2) << std::endl;
  if (!f.json_path.empty()) {
    std::ofstream out(f.json_path);
    out << report.dump(2) << "\n";
    if (!out) throw std::runtime_error("cannot write " + f.json_path);
  }
  return 0;
}

}  // namespace

void AddRollout(CLI::App* app, Command* run) {
  auto f = std::make_shared<RolloutFlags>();
  CLI::App* sub =
      app->add_subcommand("rollout", "Closed-loop evaluation through the oracle or omnid-server");
  AddEnvFlags(sub, &f->env);
  AddServerFlags(sub, &f->server);
  AddAsyncFlags(sub, &f->async);
  sub->add_option("--json", f->json_path, "write the report here");
  sub->add_flag("--oracle", f->oracle, "the scripted expert drives");
  sub->add_option("--weights", f->weights, "a=w,b=w for every request");
  sub->add_option("--profile", f->profile, "a named weight profile");
  sub->add_option("--experiment", f->experiment, "join this A/B experiment");
  sub->add_option("--temporal-ensemble", f->temporal_ensemble,
                  "ACT's temporal ensembling with weights exp(-K i) (negative: off)")
      ->capture_default_str();
  sub->add_option("--early-request", f->early_request,
                  "ask for the next chunk when M actions are left (0: off)")
      ->check(Integer(0))
      ->capture_default_str();
  sub->add_option("--video", f->video, "FILE.mp4 of the first episode");
  sub->add_option("--frames", f->frames, "FILE.png, six frames of the first episode");
  OnChosen<RolloutFlags>(sub, run, f, Rollout);
}

}  // namespace omnid::sim::cli
