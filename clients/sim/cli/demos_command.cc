// omnid-sim demos: scripted demonstrations in robomimic's HDF5 layout.
#include <iostream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>

#include "omnid/sim/robomimic_writer.h"
#include "omnid/sim/scripted_expert.h"
#include "omnid/sim/task.h"
#include "options.h"

namespace omnid::sim::cli {
namespace {
using nlohmann::json;

struct DemosFlags {
  EnvFlags env;
  int episodes = 10;
  std::string out;
  bool keep_failed = false;
  int max_attempts = 0;  // 0: 2N + 10
  int parallel = 1;
};

// robomimic's env_args attribute: the environment's name, kind and keyword arguments.
json EnvArgs(const EnvConfig& c, std::uint64_t seed) {
  json kwargs = {
      {"task", TaskName(c.task)},
      {"variant", VariantName(c.variant)},
      {"control_freq", 1.0 / kControlDt},
      {"physics_timestep", kTimestep},
      {"substeps", kSubsteps},
      {"horizon", MaxSteps(c.task)},
      {"camera_names", c.cameras},
      {"camera_height", c.image_height},
      {"camera_width", c.image_width},
      {"action",
       "absolute grip-point target x y z (m, world) + gripper command (-1 open, 1 closed)"},
      {"seed", seed}};
  if (c.variant == Variant::kDeadDepth || c.variant == Variant::kDeadRgb)
    kwargs["dead_cameras"] = c.dead_cameras;
  if (c.masks) kwargs["masks"] = TaskObjects(c.task);  // label i + 1 is object i
  if (c.randomize_appearance) kwargs["randomize"] = "appearance";
  kwargs["robot"] = RobotName(c.robot);
  // type 0: not one of robomimic's simulators; rollouts of this data happen in omnid-sim.
  return {{"env_name", "omnid-sim/" + std::string(TaskName(c.task))},
          {"type", 0},
          {"env_kwargs", kwargs}};
}

// The file's settings attribute: what a reader needs to interpret the frames.
json Settings(const EnvConfig& env, std::uint64_t seed) {
  return {{"task", TaskName(env.task)},
          {"variant", VariantName(env.variant)},
          {"seed", seed},
          {"control_hz", 1.0 / kControlDt},
          {"image_height", env.image_height},
          {"image_width", env.image_width},
          {"cameras", json(env.cameras).dump()},
          {"depth_units", "metres along the optical axis; 0 = no reading"},
          {"extrinsics_convention", "world_from_camera, OpenCV axes (x right, y down, z forward)"},
          {"gl_backend", RenderingBackend()},
          {"model_mjcf", BuildMjcf(env.task, env.variant, SceneFor(env))}};
}

// Buffers each episode and writes the successful ones (or all) in episode order.
class DemoRecorder final : public EpisodeObserver {
 public:
  DemoRecorder(RobomimicWriter* writer, int wanted, bool keep_failed)
      : writer_(writer), wanted_(wanted), keep_failed_(keep_failed) {}
  bool WantsImages(int) const override { return true; }
  void OnStep(int episode, const ObservationFrame& frame, const Action& action,
              const TabletopEnv& env) override {
    std::lock_guard<std::mutex> lock(mutex_);
    Demonstration& d = running_[episode];
    d.frames.push_back(frame);
    d.actions.push_back(action);
    d.states.push_back(env.State());
  }
  void OnEnd(int episode, const EpisodeResult& result) override {
    std::lock_guard<std::mutex> lock(mutex_);
    Demonstration d = std::move(running_[episode]);
    running_.erase(episode);
    d.seed = result.seed;
    d.success = result.success;
    finished_[episode] = std::move(d);
    while (finished_.count(next_)) {
      Demonstration& ready = finished_[next_];
      if ((ready.success || keep_failed_) && writer_->demos_written() < wanted_ && error_.empty()) {
        std::string error;
        if (!writer_->Write(ready, &error)) error_ = error;
      }
      finished_.erase(next_++);
    }
  }
  std::string error() const { return error_; }

 private:
  RobomimicWriter* writer_;
  int wanted_;
  bool keep_failed_;
  std::mutex mutex_;
  std::map<int, Demonstration> running_, finished_;
  int next_ = 0;
  std::string error_;
};

int Demos(const DemosFlags& f) {
  const EnvConfig env = ToEnvConfig(f.env, true);
  if (f.out.empty()) throw std::invalid_argument("--out FILE.hdf5 is required");
  const int n = f.episodes;
  RolloutOptions opt;
  opt.seed = f.env.seed;
  opt.parallel = f.parallel;
  opt.episodes = f.keep_failed ? n : f.max_attempts > 0 ? f.max_attempts : 2 * n + 10;
  opt.stop_after_successes = f.keep_failed ? 0 : n;
  opt.progress = !f.env.quiet;
  std::string error;
  auto writer =
      RobomimicWriter::Create(f.out, EnvArgs(env, opt.seed), Settings(env, opt.seed), &error);
  if (!writer) throw std::runtime_error(error);
  DemoRecorder recorder(writer.get(), n, f.keep_failed);
  const RolloutSummary s = RunRollouts(
      env, [&](int) { return std::make_unique<ScriptedExpert>(env.task); }, opt, &recorder);
  ReportFirstError(s);
  if (!recorder.error().empty()) throw std::runtime_error(recorder.error());
  const int written = writer->demos_written();
  if (!writer->Close(&error)) throw std::runtime_error(error);
  std::cout << json({{"out", f.out},
                     {"demos", written},
                     {"attempts", static_cast<int>(s.episodes.size())},
                     {"successes", s.successes},
                     {"mean_episode_length", s.mean_length}})
                   .dump(2)
            << std::endl;
  if (written < n) {
    std::cerr << "omnid-sim: only " << written << " of " << n << " demos succeeded within "
              << opt.episodes << " attempts\n";
    return 1;
  }
  return 0;
}

}  // namespace

void AddDemos(CLI::App* app, Command* run) {
  auto f = std::make_shared<DemosFlags>();
  CLI::App* sub =
      app->add_subcommand("demos", "Scripted demonstrations in robomimic's HDF5 layout");
  AddEnvFlags(sub, &f->env);
  sub->add_option("--episodes", f->episodes, "successful demos to write")
      ->check(Integer(1))
      ->capture_default_str();
  sub->add_option("--out", f->out, "FILE.hdf5 (required)");
  sub->add_flag("--keep-failed", f->keep_failed, "write N episodes as they come");
  sub->add_option("--max-attempts", f->max_attempts, "episodes attempted at most (0: 2N + 10)")
      ->check(Integer(0))
      ->capture_default_str();
  sub->add_option("--parallel", f->parallel, "environments at once")
      ->check(Integer(1))
      ->capture_default_str();
  OnChosen<DemosFlags>(sub, run, f, Demos);
}

}  // namespace omnid::sim::cli
