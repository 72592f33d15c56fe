// omnid-sim: the MuJoCo tabletop client. Commands: demos, rollout, render, sweep, ab.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "cli.h"
#include "omnid/sim/ab.h"
#include "omnid/sim/env.h"
#include "omnid/sim/pictures.h"
#include "omnid/sim/robomimic_writer.h"
#include "omnid/sim/rollout.h"
#include "omnid/sim/scripted_expert.h"
#include "omnid/sim/server_source.h"
#include "omnid/sim/sweep.h"
#include "policy_client.h"

namespace sim = omnid::sim;
namespace client = omnid::client;
namespace v1 = omnid::v1;
using nlohmann::json;

namespace {

// A bad --sampler is a command-line error (exit 2), found before any episode runs.
void CheckSampler(const std::string& text) {
  omnid::v1::Sampler sampler;
  std::string error;
  if (!omnid::sim::ParseSampler(text, &sampler, &error)) throw std::invalid_argument(error);
}

// The first episode error, so that a broken renderer or source is not only a count.
void ReportFirstError(const sim::RolloutSummary& s) {
  for (const auto& e : s.episodes) {
    if (!e.error.empty()) {
      std::cerr << "omnid-sim: " << s.failed_with_error
                << " episode(s) failed with an error; first (episode " << e.index
                << "): " << e.error << "\n";
      return;
    }
  }
}

struct Args {
  std::string command;
  std::map<std::string, std::string> values;
  std::vector<std::string> flags;

  bool Has(const std::string& k) const {
    return values.count(k) || std::find(flags.begin(), flags.end(), k) != flags.end();
  }
  std::string Get(const std::string& k, const std::string& fallback = "") const {
    auto it = values.find(k);
    return it == values.end() ? fallback : it->second;
  }
  long long Int(const std::string& k, long long fallback) const {
    const std::string v = Get(k);
    if (v.empty()) return fallback;
    try {
      size_t used = 0;
      const long long x = std::stoll(v, &used);
      if (used != v.size()) throw std::invalid_argument(v);
      return x;
    } catch (const std::exception&) {
      throw std::invalid_argument("--" + k + ": expected an integer, got '" + v + "'");
    }
  }
  std::uint64_t Seed() const {
    const long long s = Int("seed", 0);
    if (s < 0) throw std::invalid_argument("--seed: expected >= 0");
    return static_cast<std::uint64_t>(s);
  }
  double Double(const std::string& k, double fallback) const {
    const std::string v = Get(k);
    if (v.empty()) return fallback;
    try {
      return std::stod(v);
    } catch (const std::exception&) {
      throw std::invalid_argument("--" + k + ": expected a number, got '" + v + "'");
    }
  }
};

// Every command's options (CLI11 checks them: an unknown or misspelled option is an error with a
// hint, and --help lists them); the values land in Args as text, read by the commands below.
struct OptionDef {
  const char* name;
  const char* help;
  bool flag = false;
};

const std::vector<OptionDef> kEnvOptions = {
    {"task", "lift, stack or push"},
    {"variant",
     "nominal, background, lighting, camera_shift, distractors, object_color, depth_noise, "
     "dead_depth (the --dead-cameras' depth all invalid), dead_rgb (their RGB black), mask_noise "
     "(semantic masks dropped, shifted or eroded; with --masks)"},
    {"dead-cameras", "cameras the dead_* variants kill, comma-separated (default front)"},
    {"seed", "episode i resets from seed S + i (default 0)"},
    {"image-size", "camera images are PX x PX (default 84)"},
    {"camera-size",
     "CAM=PX[,CAM=PX]: these cameras at PX x PX instead (rollouts render a camera at the largest "
     "size the policy's experts ask for even without this)"},
    {"masks",
     "render semantic masks of the task objects (demos write <camera>_mask; rollouts send them "
     "to a policy whose experts read masks even without this flag)",
     true},
    {"robot",
     "gripper (the floating Cartesian gripper, default) or arm (a 7-joint Panda-kinematics arm "
     "with the same hand and action)"},
    {"randomize",
     "appearance: domain randomization of every episode (table and floor textures and colours, "
     "lights, object colours), drawn from its own seed stream"},
    {"quiet", "no progress bar", true}};
const std::vector<OptionDef> kConnectionOptions = {
    {"ca", "TLS: the CA certificate to trust (PEM)"},
    {"cert", "mTLS: this client's certificate (PEM)"},
    {"key", "mTLS: this client's private key (PEM)"},
    {"server-name", "TLS: the name to check the server's certificate against"},
    {"token", "bearer token (default: the OMNID_TOKEN environment variable)"}};
const std::vector<OptionDef> kServerOptions = {
    {"server", "HOST:PORT of omnid-server"},
    {"policy", "the policy to run"},
    {"sampler", "KIND[:STEPS][:euler|heun][:SIGMAS], e.g. ddim:10, consistency:3, flow:3:heun"},
    {"image-encoding", "raw or png"},
    {"n-obs-steps", "observation history (default: the policy's)"},
    {"n-action-steps", "actions executed per chunk (default: the chunk's)"},
    {"parallel", "environments at once"},
    {"episodes", "episodes (per point / variant)"}};

const std::vector<OptionDef> kAsyncOptions = {
    {"latency",
     "asynchronous execution: fixed:D (D control steps pass between a request's observation and "
     "its chunk; deterministic), measured[:SCALE] (each request's wall-clock latency x SCALE), "
     "none (default: the world waits for the server)"},
    {"async",
     "the switch to a new chunk: naive (default), latest_only, average, weighted_average, "
     "conservative (LeRobot's), ensemble (temporal ensembling), or server-side inpaint, rtc, bid"},
    {"chunk-size-threshold",
     "LeRobot's: ask when the actions left / chunk size <= this (default: after n_action_steps)"},
    {"rtc-schedule", "server-side strategies: the soft mask, exp (default), linear or hard"},
    {"beta-max", "rtc: the guidance weight's ceiling (default: the server's, 5)"},
    {"candidates", "bid: candidate chunks per request (default: the policy's)"}};

struct CommandDef {
  const char* name;
  const char* help;
  std::vector<std::vector<OptionDef>> groups;
};

const std::vector<CommandDef>& Commands() {
  static const std::vector<CommandDef> commands = {
      {"demos",
       "Scripted demonstrations in robomimic's HDF5 layout",
       {kEnvOptions,
        {{"episodes", "successful demos to write"},
         {"out", "FILE.hdf5"},
         {"keep-failed", "write N episodes as they come", true},
         {"max-attempts", "episodes attempted at most (default 2N + 10)"},
         {"parallel", "environments at once"}}}},
      {"rollout",
       "Closed-loop evaluation through the oracle or omnid-server",
       {kEnvOptions,
        kServerOptions,
        kAsyncOptions,
        {{"json", "write the report here"},
         {"oracle", "the scripted expert drives", true},
         {"weights", "a=w,b=w for every request"},
         {"profile", "a named weight profile"},
         {"experiment", "join this A/B experiment"},
         {"temporal-ensemble", "ACT's temporal ensembling with weights exp(-K i)"},
         {"early-request", "ask for the next chunk when M actions are left"},
         {"video", "FILE.mp4 of the first episode"},
         {"frames", "FILE.png, six frames of the first episode"}}}},
      {"render",
       "A picture of every camera after reset",
       {kEnvOptions,
        {{"seeds", "rows (one seed each)"},
         {"out", "FILE.png"},
         {"out-dir", "with --variant all: DIR/<variant>.png"},
         {"scale", "picture scale"}}}},
      {"sweep",
       "Every weight point on the same seeds through the server",
       {kEnvOptions,
        kServerOptions,
        kAsyncOptions,
        {{"experts", "A,B[,C]"},
         {"grid", "weight step (default 0.1)"},
         {"csv", "FILE.csv"},
         {"png", "FILE.png"}}}},
      {"ab",
       "Many robots run episodes under an experiment and report each outcome",
       {kEnvOptions,
        kConnectionOptions,
        kAsyncOptions,
        {{"server", "HOST:PORT of omnid-server"},
         {"experiment", "the experiment"},
         {"robots", "robots at once (default 16)"},
         {"episodes", "episodes in all (default 200)"},
         {"json", "FILE.json"},
         {"png", "FILE.png"},
         {"window", "traffic-share window (default 40)"},
         {"robot-prefix", "robot ids are PREFIX-<i>"}}}}};
  return commands;
}

// TLS files and the bearer token of the server options.
omnid::client::ConnectionOptions ConnectionFromArgs(const Args& a) {
  omnid::client::ConnectionOptions c;
  c.ca_file = a.Get("ca");
  c.cert_file = a.Get("cert");
  c.key_file = a.Get("key");
  c.server_name = a.Get("server-name");
  const char* env = std::getenv("OMNID_TOKEN");
  c.token = a.Has("token") ? a.Get("token") : env ? env : "";
  return c;
}

// The asynchronous-execution options (kAsyncOptions) into `opt`.
void AsyncFromArgs(const Args& a, sim::RolloutOptions* opt) {
  std::string error;
  if (a.Has("latency") && !sim::ParseLatency(a.Get("latency"), &opt->latency, &error))
    throw std::invalid_argument(error);
  if (a.Has("async") && !sim::ParseAsyncStrategy(a.Get("async"), &opt->async))
    throw std::invalid_argument("--async: unknown strategy '" + a.Get("async") +
                                "' (naive, latest_only, average, weighted_average, conservative, "
                                "ensemble, inpaint, rtc, bid)");
  if (a.Has("async") && !opt->latency.asynchronous())
    throw std::invalid_argument("--async: needs --latency fixed:D or measured[:SCALE]");
  opt->chunk_size_threshold = a.Double("chunk-size-threshold", 0);
  if (opt->chunk_size_threshold < 0 || opt->chunk_size_threshold > 1)
    throw std::invalid_argument("--chunk-size-threshold: expected 0..1");
  const std::string schedule = a.Get("rtc-schedule");
  if (!schedule.empty() && schedule != "exp" && schedule != "linear" && schedule != "hard")
    throw std::invalid_argument("--rtc-schedule: expected exp, linear or hard");
  opt->real_time.schedule = schedule;
  opt->real_time.beta_max = a.Double("beta-max", 0);
  opt->real_time.candidates = static_cast<int>(a.Int("candidates", 0));
  if (opt->real_time.beta_max < 0 || opt->real_time.candidates < 0)
    throw std::invalid_argument("--beta-max and --candidates must be >= 0");
}

// Parses the command line; returns -1 to go on, else the exit status (help, or a bad line: 2).
int Parse(int argc, char** argv, Args* a) {
  CLI::App app{"omnid-sim: the MuJoCo tabletop client (demos, rollouts, sweeps, A/B runs)"};
  app.require_subcommand(1);
  std::map<std::string, std::map<std::string, std::string>> values;
  std::map<std::string, std::map<std::string, bool>> flags;
  for (const CommandDef& c : Commands()) {
    CLI::App* sub = app.add_subcommand(c.name, c.help);
    std::set<std::string> seen;
    for (const auto& group : c.groups)
      for (const OptionDef& o : group) {
        if (!seen.insert(o.name).second) continue;
        const std::string flag = std::string("--") + o.name;
        if (o.flag)
          sub->add_flag(flag, flags[c.name][o.name], o.help);
        else
          sub->add_option(flag, values[c.name][o.name], o.help);
      }
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return omnid::cli::Exit(app, e, "omnid-sim");
  }
  for (const CLI::App* sub : app.get_subcommands()) {
    a->command = sub->get_name();
    for (const auto& [name, v] : values[a->command])
      if (sub->count("--" + name)) a->values[name] = v;
    for (const auto& [name, on] : flags[a->command])
      if (on) a->flags.push_back(name);
  }
  return -1;
}

sim::EnvConfig EnvFromArgs(const Args& a) {
  sim::EnvConfig c;
  const std::string task = a.Get("task");
  if (task.empty()) throw std::invalid_argument("--task is required (lift, stack, push)");
  const auto t = sim::ParseTask(task);
  if (!t) throw std::invalid_argument("--task: unknown task '" + task + "' (lift, stack, push)");
  c.task = *t;
  const std::string variant = a.Get("variant", "nominal");
  const auto v = sim::ParseVariant(variant);
  if (!v) throw std::invalid_argument("--variant: unknown variant '" + variant + "'");
  c.variant = *v;
  if (a.Has("dead-cameras")) {
    c.dead_cameras.clear();
    std::stringstream list(a.Get("dead-cameras"));
    for (std::string cam; std::getline(list, cam, ',');) {
      if (std::find(c.cameras.begin(), c.cameras.end(), cam) == c.cameras.end())
        throw std::invalid_argument("--dead-cameras: unknown camera '" + cam +
                                    "' (front, side, wrist)");
      c.dead_cameras.push_back(cam);
    }
  }
  const int size = static_cast<int>(a.Int("image-size", 84));
  if (size < 16 || size > 640) throw std::invalid_argument("--image-size: expected 16..640");
  c.image_width = c.image_height = size;
  if (a.Has("camera-size")) {
    std::stringstream list(a.Get("camera-size"));
    for (std::string item; std::getline(list, item, ',');) {
      const size_t eq = item.find('=');
      const std::string cam = item.substr(0, eq);
      if (eq == std::string::npos ||
          std::find(c.cameras.begin(), c.cameras.end(), cam) == c.cameras.end())
        throw std::invalid_argument(
            "--camera-size: expected CAM=PX with CAM front, side or wrist, got '" + item + "'");
      const int px = std::atoi(item.substr(eq + 1).c_str());
      if (px < 16 || px > 640)
        throw std::invalid_argument("--camera-size: " + cam + ": expected 16..640 pixels");
      c.camera_sizes[cam] = px;
    }
  }
  c.masks = a.Has("masks");
  if (a.Has("robot")) {
    const auto r = sim::ParseRobot(a.Get("robot"));
    if (!r)
      throw std::invalid_argument("--robot: expected gripper or arm, got '" + a.Get("robot") + "'");
    c.robot = *r;
  }
  if (a.Has("randomize")) {
    if (a.Get("randomize") != "appearance")
      throw std::invalid_argument("--randomize: expected 'appearance', got '" + a.Get("randomize") +
                                  "'");
    c.randomize_appearance = true;
  }
  if (c.variant == sim::Variant::kMaskNoise && !c.masks && a.command == "demos")
    throw std::invalid_argument("--variant mask_noise: needs --masks");
  return c;
}

json EnvArgs(const sim::EnvConfig& c, std::uint64_t seed) {
  json kwargs = {
      {"task", sim::TaskName(c.task)},
      {"variant", sim::VariantName(c.variant)},
      {"control_freq", 1.0 / sim::kControlDt},
      {"physics_timestep", sim::kTimestep},
      {"substeps", sim::kSubsteps},
      {"horizon", sim::MaxSteps(c.task)},
      {"camera_names", c.cameras},
      {"camera_height", c.image_height},
      {"camera_width", c.image_width},
      {"action",
       "absolute grip-point target x y z (m, world) + gripper command (-1 open, 1 closed)"},
      {"seed", seed}};
  if (c.variant == sim::Variant::kDeadDepth || c.variant == sim::Variant::kDeadRgb)
    kwargs["dead_cameras"] = c.dead_cameras;
  if (c.masks) kwargs["masks"] = sim::TaskObjects(c.task);  // label i + 1 is object i
  if (c.randomize_appearance) kwargs["randomize"] = "appearance";
  kwargs["robot"] = sim::RobotName(c.robot);
  // type 0: not one of robomimic's simulators; rollouts of this data happen in omnid-sim.
  return {{"env_name", "omnid-sim/" + std::string(sim::TaskName(c.task))},
          {"type", 0},
          {"env_kwargs", kwargs}};
}

// Buffers each episode and writes the successful ones (or all) in episode order.
class DemoRecorder final : public sim::EpisodeObserver {
 public:
  DemoRecorder(sim::RobomimicWriter* writer, int wanted, bool keep_failed)
      : writer_(writer), wanted_(wanted), keep_failed_(keep_failed) {}
  bool WantsImages(int) const override { return true; }
  void OnStep(int episode, const sim::ObservationFrame& frame, const sim::Action& action,
              const sim::TabletopEnv& env) override {
    std::lock_guard<std::mutex> lock(mutex_);
    sim::Demonstration& d = running_[episode];
    d.frames.push_back(frame);
    d.actions.push_back(action);
    d.states.push_back(env.State());
  }
  void OnEnd(int episode, const sim::EpisodeResult& result) override {
    std::lock_guard<std::mutex> lock(mutex_);
    sim::Demonstration d = std::move(running_[episode]);
    running_.erase(episode);
    d.seed = result.seed;
    d.success = result.success;
    finished_[episode] = std::move(d);
    while (finished_.count(next_)) {
      sim::Demonstration& ready = finished_[next_];
      if ((ready.success || keep_failed_) && writer_->demos_written() < wanted_ && error_.empty()) {
        std::string error;
        if (!writer_->Write(ready, &error)) error_ = error;
      }
      finished_.erase(next_++);
    }
  }
  std::string error() const { return error_; }

 private:
  sim::RobomimicWriter* writer_;
  int wanted_;
  bool keep_failed_;
  std::mutex mutex_;
  std::map<int, sim::Demonstration> running_, finished_;
  int next_ = 0;
  std::string error_;
};

int Demos(const Args& a) {
  const sim::EnvConfig env = EnvFromArgs(a);
  const int n = static_cast<int>(a.Int("episodes", 10));
  const std::string out = a.Get("out");
  if (out.empty()) throw std::invalid_argument("--out FILE.hdf5 is required");
  if (n < 1) throw std::invalid_argument("--episodes: expected >= 1");
  const std::uint64_t seed = a.Seed();
  const bool keep_failed = a.Has("keep-failed");

  sim::RolloutOptions opt;
  opt.seed = seed;
  opt.parallel = static_cast<int>(a.Int("parallel", 1));
  opt.episodes = keep_failed ? n : static_cast<int>(a.Int("max-attempts", 2LL * n + 10));
  opt.stop_after_successes = keep_failed ? 0 : n;
  opt.progress = !a.Has("quiet");

  json settings = {
      {"task", sim::TaskName(env.task)},
      {"variant", sim::VariantName(env.variant)},
      {"seed", seed},
      {"control_hz", 1.0 / sim::kControlDt},
      {"image_height", env.image_height},
      {"image_width", env.image_width},
      {"cameras", json(env.cameras).dump()},
      {"depth_units", "metres along the optical axis; 0 = no reading"},
      {"extrinsics_convention", "world_from_camera, OpenCV axes (x right, y down, z forward)"},
      {"gl_backend", sim::RenderingBackend()},
      {"model_mjcf", sim::BuildMjcf(env.task, env.variant, sim::SceneFor(env))}};
  std::string error;
  auto writer = sim::RobomimicWriter::Create(out, EnvArgs(env, seed), settings, &error);
  if (!writer) throw std::runtime_error(error);
  DemoRecorder recorder(writer.get(), n, keep_failed);
  const sim::RolloutSummary s = sim::RunRollouts(
      env, [&](int) { return std::make_unique<sim::ScriptedExpert>(env.task); }, opt, &recorder);
  ReportFirstError(s);
  if (!recorder.error().empty()) throw std::runtime_error(recorder.error());
  const int written = writer->demos_written();
  if (!writer->Close(&error)) throw std::runtime_error(error);
  json report = {{"out", out},
                 {"demos", written},
                 {"attempts", static_cast<int>(s.episodes.size())},
                 {"successes", s.successes},
                 {"mean_episode_length", s.mean_length}};
  std::cout << report.dump(2) << std::endl;
  if (written < n) {
    std::cerr << "omnid-sim: only " << written << " of " << n << " demos succeeded within "
              << opt.episodes << " attempts\n";
    return 1;
  }
  return 0;
}

// Records the first episode as a video and a frame grid.
class FirstEpisodeRecorder final : public sim::EpisodeObserver {
 public:
  FirstEpisodeRecorder(std::string video, std::string frames) : frames_path_(std::move(frames)) {
    if (!video.empty()) video_ = std::make_unique<sim::VideoRecorder>(video);
  }
  bool WantsImages(int episode) const override { return episode == 0; }
  void OnStep(int episode, const sim::ObservationFrame& frame, const sim::Action&,
              const sim::TabletopEnv&) override {
    if (episode != 0) return;
    cv::Mat img = sim::ComposeViews(frame, 3, true, "t=" + std::to_string(frame.step));
    if (video_ && !video_->Add(img)) video_error_ = true;
    if (!frames_path_.empty()) grid_.push_back(img);
  }
  void OnEnd(int episode, const sim::EpisodeResult&) override {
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
    if (!sim::WritePng(frames_path_, sim::StackRows(rows))) {
      *error = "cannot write " + frames_path_;
      return false;
    }
    return true;
  }

 private:
  std::unique_ptr<sim::VideoRecorder> video_;
  std::string frames_path_;
  std::vector<cv::Mat> grid_;
  bool video_error_ = false;
};

int Rollout(const Args& a) {
  sim::EnvConfig env = EnvFromArgs(a);
  sim::RolloutOptions opt;
  opt.episodes = static_cast<int>(a.Int("episodes", 10));
  opt.seed = a.Seed();
  opt.parallel = static_cast<int>(a.Int("parallel", 1));
  opt.n_obs_steps = static_cast<int>(a.Int("n-obs-steps", 2));
  opt.n_action_steps = static_cast<int>(a.Int("n-action-steps", 0));
  opt.temporal_ensemble_k = a.Double("temporal-ensemble", -1);
  opt.early_request = static_cast<int>(a.Int("early-request", 0));
  opt.progress = !a.Has("quiet");
  AsyncFromArgs(a, &opt);
  if (opt.episodes < 1 || opt.parallel < 1 || opt.n_obs_steps < 1 || opt.n_action_steps < 0 ||
      opt.early_request < 0)
    throw std::invalid_argument(
        "--episodes, --parallel, --n-obs-steps must be >= 1; --n-action-steps, --early-request >= "
        "0");

  sim::ActionSourceFactory factory;
  std::string source_name;
  bool source_needs_images = false;
  if (a.Has("server") == a.Has("oracle"))
    throw std::invalid_argument("rollout needs either --oracle or --server HOST:PORT --policy P");
  if (a.Has("server")) {
    sim::ServerSourceOptions server;
    server.target = a.Get("server");
    server.connection = ConnectionFromArgs(a);
    server.policy = a.Get("policy");
    server.profile = a.Get("profile");
    server.experiment = a.Get("experiment");
    server.sampler = a.Get("sampler");
    CheckSampler(server.sampler);
    if (a.Has("image-encoding")) server.image_encoding = a.Get("image-encoding");
    if (server.policy.empty()) throw std::invalid_argument("--server needs --policy P");
    std::string error;
    if (!sim::ParseWeights(a.Get("weights"), &server.weights, &error))
      throw std::invalid_argument(error);
    sim::ServerPolicyFacts facts;
    factory = sim::MakeServerSourceFactory(server, &error, &facts);
    if (!factory) {
      std::cerr << "omnid-sim: " << error << "\n";
      return 2;
    }
    if (!a.Has("n-obs-steps"))
      opt.n_obs_steps = facts.n_obs_steps;  // the policy's, unless overridden
    source_name = "server " + server.target + " policy " + server.policy;
    source_needs_images = facts.needs_images;
    sim::AskedFor(facts, &env);
  } else {
    source_name = "oracle";  // reads privileged state, needs no images
    factory = [&](int) { return std::make_unique<sim::ScriptedExpert>(env.task); };
  }

  FirstEpisodeRecorder recorder(a.Get("video"), a.Get("frames"));
  const bool record = a.Has("video") || a.Has("frames");
  const sim::RolloutSummary s = sim::RunRollouts(env, factory, opt, record ? &recorder : nullptr);
  ReportFirstError(s);
  std::string error;
  if (record && !recorder.Finish(&error)) throw std::runtime_error(error);

  json episodes = json::array();
  for (const auto& e : s.episodes) {
    json j = {{"index", e.index},
              {"seed", e.seed},
              {"success", e.success},
              {"subgoal", e.subgoal},
              {"length", e.length}};
    if (!e.error.empty()) j["error"] = e.error;
    if (opt.latency.asynchronous()) {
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
    episodes.push_back(j);
  }
  json report = {
      {"task", sim::TaskName(env.task)},
      {"variant", sim::VariantName(env.variant)},
      {"source", source_name},
      {"sampler", a.Has("sampler")  ? a.Get("sampler")
                  : a.Has("server") ? std::string("policy default")
                                    : std::string("none")},
      {"seed", opt.seed},
      {"episodes", static_cast<int>(s.episodes.size())},
      {"successes", s.successes},
      {"success_rate", s.success_rate},
      {"success_rate_wilson95", {s.wilson_low, s.wilson_high}},
      {"subgoal", sim::SubgoalName(env.task)},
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
      {"latency", sim::LatencyName(opt.latency)},
      {"async", sim::AsyncStrategyName(opt.async)},
      {"mean_latency_steps", s.mean_latency_steps},
      {"mean_boundary_jerk_m", s.mean_boundary_jerk},
      {"mean_within_jerk_m", s.mean_within_jerk},
      {"mean_starved_steps", s.mean_starved_steps},
      {"parallel", opt.parallel},
      {"gl_backend", record || source_needs_images ? sim::RenderingBackend() : "none"},
      {"per_episode", episodes}};
  json printed = report;
  printed.erase("per_episode");
  std::cout << printed.dump(2) << std::endl;
  const std::string path = a.Get("json");
  if (!path.empty()) {
    std::ofstream f(path);
    f << report.dump(2) << "\n";
    if (!f) throw std::runtime_error("cannot write " + path);
  }
  return 0;
}

std::vector<std::string> SplitList(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

int Sweep(const Args& a) {
  sim::ServerSourceOptions server;
  server.target = a.Get("server");
  server.connection = ConnectionFromArgs(a);
  server.policy = a.Get("policy");
  server.sampler = a.Get("sampler");
  CheckSampler(server.sampler);
  if (a.Has("image-encoding")) server.image_encoding = a.Get("image-encoding");
  if (server.target.empty() || server.policy.empty())
    throw std::invalid_argument("sweep needs --server HOST:PORT and --policy P");
  const std::vector<std::string> experts = SplitList(a.Get("experts"));
  std::string error;
  const std::vector<sim::WeightPoint> grid =
      sim::WeightGrid(experts, a.Double("grid", 0.1), &error);
  if (grid.empty()) throw std::invalid_argument(error);
  const std::vector<std::string> variants = SplitList(a.Get("variant", "nominal"));
  if (variants.empty()) throw std::invalid_argument("--variant: expected a list of variants");
  sim::ServerPolicyFacts facts;
  if (!sim::MakeServerSourceFactory(server, &error, &facts)) {
    std::cerr << "omnid-sim: " << error << "\n";
    return 2;
  }
  sim::RolloutOptions opt;
  opt.episodes = static_cast<int>(a.Int("episodes", 20));
  opt.seed = a.Seed();
  opt.parallel = static_cast<int>(a.Int("parallel", 1));
  opt.n_obs_steps = static_cast<int>(a.Int("n-obs-steps", facts.n_obs_steps));
  opt.n_action_steps = static_cast<int>(a.Int("n-action-steps", 0));
  opt.progress = false;
  AsyncFromArgs(a, &opt);
  if (opt.episodes < 1 || opt.parallel < 1)
    throw std::invalid_argument("--episodes and --parallel must be >= 1");

  std::vector<sim::SweepResult> results;
  const size_t total = grid.size() * variants.size();
  const auto t0 = std::chrono::steady_clock::now();
  for (const std::string& variant : variants) {
    Args va = a;
    va.values["variant"] = variant;
    sim::EnvConfig env = EnvFromArgs(va);
    sim::AskedFor(facts, &env);
    for (const sim::WeightPoint& point : grid) {
      server.weights = point;
      auto factory = sim::MakeServerSourceFactory(server, &error);
      if (!factory) throw std::runtime_error(error);
      sim::SweepResult r{variant, point, sim::RunRollouts(env, factory, opt)};
      ReportFirstError(r.summary);
      results.push_back(r);
      std::string w;
      for (const auto& e : experts)
        w += (w.empty() ? "" : " ") + e + "=" + std::to_string(point.at(e)).substr(0, 4);
      const double elapsed =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::cerr << "[" << results.size() << "/" << total << "] " << variant << " " << w
                << "  success " << r.summary.successes << "/" << r.summary.episodes.size() << " ["
                << std::fixed << std::setprecision(2) << r.summary.wilson_low << ", "
                << r.summary.wilson_high << "]  " << std::setprecision(0) << elapsed << " s, ~"
                << elapsed / double(results.size()) * double(total - results.size()) << " s left"
                << std::endl;
    }
  }
  const std::string csv = a.Get("csv", "sweep.csv"), png = a.Get("png", "sweep.png");
  if (!sim::WriteSweepCsv(csv, experts, results, &error)) throw std::runtime_error(error);
  const std::string title = server.policy + " on " + a.Get("task") + ", " +
                            std::to_string(opt.episodes) + " episodes per point (seed " +
                            std::to_string(opt.seed) + ")";
  if (!sim::WritePng(png, sim::PlotSweep(experts, results, title)))
    throw std::runtime_error("cannot write " + png);
  json best = json::object();
  for (const std::string& variant : variants) {
    const sim::SweepResult* b = nullptr;
    for (const auto& r : results) {
      if (r.variant == variant &&
          (b == nullptr || r.summary.success_rate > b->summary.success_rate))
        b = &r;
    }
    best[variant] = {{"weights", b->weights},
                     {"success_rate", b->summary.success_rate},
                     {"wilson95", {b->summary.wilson_low, b->summary.wilson_high}}};
  }
  std::cout
      << json({{"csv", csv}, {"png", png}, {"points", results.size()}, {"best", best}}).dump(2)
      << std::endl;
  return 0;
}

// Reports each finished episode's outcome to the experiment and keeps the timeline.
class OutcomeReporter final : public sim::EpisodeObserver {
 public:
  OutcomeReporter(client::PolicyClient* c, std::string experiment,
                  std::shared_ptr<sim::EpisodeArmLog> log)
      : client_(c), experiment_(std::move(experiment)), log_(std::move(log)) {}
  bool WantsImages(int) const override { return false; }
  void OnStep(int, const sim::ObservationFrame&, const sim::Action&,
              const sim::TabletopEnv&) override {}
  void OnEnd(int, const sim::EpisodeResult& r) override {
    sim::EpisodeArmLog::Entry e;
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
  std::vector<sim::AbEvent> events() {
    std::lock_guard<std::mutex> lock(mu_);
    return events_;
  }
  int failed_reports() const { return failed_reports_; }
  const std::string& last_error() const { return last_error_; }

 private:
  client::PolicyClient* client_;
  std::string experiment_;
  std::shared_ptr<sim::EpisodeArmLog> log_;
  std::mutex mu_;
  std::vector<sim::AbEvent> events_;
  int failed_reports_ = 0;
  std::string last_error_;
};

int Ab(const Args& a) {
  sim::ServerSourceOptions server;
  server.target = a.Get("server");
  server.connection = ConnectionFromArgs(a);
  server.experiment = a.Get("experiment");
  if (server.target.empty() || server.experiment.empty())
    throw std::invalid_argument("ab needs --server HOST:PORT and --experiment E");
  client::PolicyClient c(server.target, 30.0, server.connection);
  v1::ExperimentReport before;
  if (grpc::Status s = c.GetExperiment(server.experiment, &before); !s.ok()) {
    std::cerr << "omnid-sim: experiment " << server.experiment << ": " << s.error_message() << "\n";
    return 2;
  }
  server.policy = before.policy();
  server.robot_id = a.Get("robot-prefix", "ab-robot");
  server.arm_log = std::make_shared<sim::EpisodeArmLog>();
  std::string error;
  sim::ServerPolicyFacts facts;
  auto factory = sim::MakeServerSourceFactory(server, &error, &facts);
  if (!factory) {
    std::cerr << "omnid-sim: " << error << "\n";
    return 2;
  }
  sim::EnvConfig env = EnvFromArgs(a);
  sim::AskedFor(facts, &env);
  sim::RolloutOptions opt;
  opt.episodes = static_cast<int>(a.Int("episodes", 200));
  opt.parallel = static_cast<int>(a.Int("robots", 16));
  opt.seed = a.Seed();
  opt.n_obs_steps = facts.n_obs_steps;
  opt.progress = !a.Has("quiet");
  AsyncFromArgs(a, &opt);
  OutcomeReporter reporter(&c, server.experiment, server.arm_log);
  const sim::RolloutSummary s = sim::RunRollouts(env, factory, opt, &reporter);
  ReportFirstError(s);
  if (reporter.failed_reports() > 0)
    std::cerr << "omnid-sim: " << reporter.failed_reports()
              << " reports failed: " << reporter.last_error() << "\n";
  v1::ExperimentReport report;
  if (grpc::Status st = c.GetExperiment(server.experiment, &report); !st.ok())
    throw std::runtime_error(st.error_message());
  std::vector<std::string> arms;
  json arms_json = json::object();
  std::cout << "experiment " << report.name() << " (" << report.mode() << ", policy "
            << report.policy() << ", control " << report.control_arm() << ")\n";
  std::cout << "arm            episodes  success  Wilson 95%       traffic  p-value  p50 ms\n";
  for (const auto& arm : report.arms()) {
    arms.push_back(arm.name());
    std::printf("%-14s %8lld  %6.3f  [%5.3f, %5.3f]  %6.3f  %7.4f  %6.1f\n", arm.name().c_str(),
                static_cast<long long>(arm.episodes()), arm.success_rate(), arm.ci95_low(),
                arm.ci95_high(), arm.traffic_share(), arm.p_value_vs_control(),
                arm.latency_p50_ms());
    arms_json[arm.name()] = {{"episodes", arm.episodes()},
                             {"successes", arm.successes()},
                             {"success_rate", arm.success_rate()},
                             {"ci95", {arm.ci95_low(), arm.ci95_high()}},
                             {"traffic_share", arm.traffic_share()},
                             {"p_value_vs_control", arm.p_value_vs_control()},
                             {"latency_p50_ms", arm.latency_p50_ms()}};
  }
  const auto events = reporter.events();
  const std::string png = a.Get("png", "ab.png");
  const std::string title = report.name() + " on " + a.Get("task") + " (" +
                            a.Get("variant", "nominal") + "), " + std::to_string(opt.parallel) +
                            " robots";
  if (!sim::WritePng(png, sim::PlotAb(events, arms, static_cast<int>(a.Int("window", 40)), title)))
    throw std::runtime_error("cannot write " + png);
  json timeline = json::array();
  for (const auto& e : events) timeline.push_back({{"arm", e.arm}, {"success", e.success}});
  const json out = {
      {"experiment", report.name()}, {"mode", report.mode()}, {"episodes", s.episodes.size()},
      {"reported", events.size()},   {"arms", arms_json},     {"png", png},
      {"timeline", timeline}};
  const std::string path = a.Get("json");
  if (!path.empty()) std::ofstream(path) << out.dump(2) << "\n";
  std::cout << "picture: " << png << std::endl;
  return 0;
}

int RenderOne(sim::EnvConfig config, const Args& a, const std::string& out) {
  const int seeds = static_cast<int>(a.Int("seeds", 2));
  const std::uint64_t seed = a.Seed();
  const int scale =
      static_cast<int>(a.Int("scale", std::max<long long>(1, 252 / config.image_width)));
  std::string error;
  auto env = sim::TabletopEnv::Create(config, &error);
  if (!env) throw std::runtime_error(error);
  std::vector<cv::Mat> rows;
  for (int i = 0; i < seeds; ++i) {
    env->Reset(seed + i);
    const std::string label =
        std::string(sim::VariantName(config.variant)) + " s" + std::to_string(seed + i);
    rows.push_back(sim::ComposeViews(env->Observe(true), scale, true, label));
  }
  if (!sim::WritePng(out, sim::StackRows(rows))) throw std::runtime_error("cannot write " + out);
  std::cout << out << "\n";
  return 0;
}

// --variant all --out-dir DIR writes DIR/<variant>.png for every variant (docs/variants).
int Render(const Args& a) {
  if (a.Get("variant") == "all") {
    const std::string dir = a.Get("out-dir", ".");
    Args one = a;
    one.values.erase("variant");
    sim::EnvConfig config = EnvFromArgs(one);
    const bool masks = config.masks;
    for (sim::Variant v : sim::AllVariants()) {
      config.variant = v;
      config.masks = masks || v == sim::Variant::kMaskNoise;  // its picture is of the masks
      RenderOne(config, a, dir + "/" + std::string(sim::VariantName(v)) + ".png");
    }
    return 0;
  }
  return RenderOne(EnvFromArgs(a), a, a.Get("out", "render.png"));
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  if (const int rc = Parse(argc, argv, &a); rc >= 0) return rc;
  try {
    if (a.command == "demos") return Demos(a);
    if (a.command == "rollout") return Rollout(a);
    if (a.command == "render") return Render(a);
    if (a.command == "sweep") return Sweep(a);
    if (a.command == "ab") return Ab(a);
    return 2;
  } catch (const std::invalid_argument& e) {
    std::cerr << "omnid-sim: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "omnid-sim: " << e.what() << "\n";
    return 1;
  }
}
