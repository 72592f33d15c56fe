#include "options.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "omnid/sim/async.h"

namespace omnid::sim::cli {
namespace {

std::vector<std::string> Split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string item; std::getline(in, item, ',');)
    if (!item.empty()) out.push_back(item);
  return out;
}

bool IsCamera(const EnvConfig& c, const std::string& cam) {
  return std::find(c.cameras.begin(), c.cameras.end(), cam) != c.cameras.end();
}

void ParseCameraSizes(const std::string& text, EnvConfig* c) {
  for (const std::string& item : Split(text)) {
    const size_t eq = item.find('=');
    const std::string cam = item.substr(0, eq);
    if (eq == std::string::npos || !IsCamera(*c, cam))
      throw std::invalid_argument(
          "--camera-size: expected CAM=PX with CAM front, side or wrist, got '" + item + "'");
    const int px = std::atoi(item.substr(eq + 1).c_str());
    if (px < 16 || px > 640)
      throw std::invalid_argument("--camera-size: " + cam + ": expected 16..640 pixels");
    c->camera_sizes[cam] = px;
  }
}

}  // namespace

CLI::Validator Integer(long long lo, long long hi) {
  const std::string range = hi >= (1LL << 53) ? ">= " + std::to_string(lo)
                                              : std::to_string(lo) + ".." + std::to_string(hi);
  return CLI::Validator(
      [lo, hi, range](std::string& v) -> std::string {
        long long x = 0;
        size_t used = 0;
        try {
          x = std::stoll(v, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used == 0 || used != v.size()) return "expected an integer, got '" + v + "'";
        if (x < lo || x > hi) return "expected an integer " + range + ", got " + v;
        return "";
      },
      "INT " + range);
}

CLI::Validator Number(double lo, double hi) {
  return CLI::Validator(
      [lo, hi](std::string& v) -> std::string {
        double x = 0;
        size_t used = 0;
        try {
          x = std::stod(v, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used == 0 || used != v.size() || !std::isfinite(x))
          return "expected a number, got '" + v + "'";
        if (x < lo || x > hi) return "expected a number in range, got " + v;
        return "";
      },
      hi >= 1e300 ? ">= " + std::to_string(lo) : "");
}

void AddEnvFlags(CLI::App* app, EnvFlags* f) {
  app->add_option("--task", f->task, "lift, stack or push (required)");
  app->add_option("--variant", f->variant,
                  "nominal, background, lighting, camera_shift, distractors, object_color, "
                  "depth_noise, dead_depth (the --dead-cameras' depth all invalid), dead_rgb "
                  "(their RGB black), mask_noise (semantic masks dropped, shifted or eroded; with "
                  "--masks)")
      ->capture_default_str();
  app->add_option("--dead-cameras", f->dead_cameras,
                  "cameras the dead_* variants kill, comma-separated (default front)");
  app->add_option("--seed", f->seed, "episode i resets from seed S + i")
      ->check(Integer(0))
      ->capture_default_str();
  app->add_option("--image-size", f->image_size, "camera images are PX x PX")
      ->check(Integer(16, 640))
      ->capture_default_str();
  app->add_option("--camera-size", f->camera_size,
                  "CAM=PX[,CAM=PX]: these cameras at PX x PX instead (rollouts render a camera at "
                  "the largest size the policy's experts ask for even without this)");
  app->add_flag("--masks", f->masks,
                "render semantic masks of the task objects (demos write <camera>_mask; rollouts "
                "send them to a policy whose experts read masks even without this flag)");
  app->add_option("--robot", f->robot,
                  "gripper (the floating Cartesian gripper) or arm (a 7-joint Panda-kinematics "
                  "arm with the same hand and action)")
      ->capture_default_str();
  app->add_option("--randomize", f->randomize,
                  "appearance: domain randomization of every episode (table and floor textures "
                  "and colours, lights, object colours), drawn from its own seed stream");
  app->add_flag("--quiet", f->quiet, "no progress bar");
}

EnvConfig ToEnvConfig(const EnvFlags& f, bool demos) {
  EnvConfig c;
  if (f.task.empty()) throw std::invalid_argument("--task is required (lift, stack, push)");
  const auto t = ParseTask(f.task);
  if (!t) throw std::invalid_argument("--task: unknown task '" + f.task + "' (lift, stack, push)");
  c.task = *t;
  const auto v = ParseVariant(f.variant);
  if (!v) throw std::invalid_argument("--variant: unknown variant '" + f.variant + "'");
  c.variant = *v;
  if (!f.dead_cameras.empty()) {
    c.dead_cameras.clear();
    for (const std::string& cam : Split(f.dead_cameras)) {
      if (!IsCamera(c, cam))
        throw std::invalid_argument("--dead-cameras: unknown camera '" + cam +
                                    "' (front, side, wrist)");
      c.dead_cameras.push_back(cam);
    }
  }
  c.image_width = c.image_height = f.image_size;
  ParseCameraSizes(f.camera_size, &c);
  c.masks = f.masks;
  const auto r = ParseRobot(f.robot);
  if (!r) throw std::invalid_argument("--robot: expected gripper or arm, got '" + f.robot + "'");
  c.robot = *r;
  if (!f.randomize.empty() && f.randomize != "appearance")
    throw std::invalid_argument("--randomize: expected 'appearance', got '" + f.randomize + "'");
  c.randomize_appearance = !f.randomize.empty();
  if (demos && c.variant == Variant::kMaskNoise && !c.masks)
    throw std::invalid_argument("--variant mask_noise: needs --masks");
  return c;
}

void AddConnectionFlags(CLI::App* app, ConnectionFlags* f) {
  app->add_option("--ca", f->ca, "TLS: the CA certificate to trust (PEM)");
  app->add_option("--cert", f->cert, "mTLS: this client's certificate (PEM)");
  app->add_option("--key", f->key, "mTLS: this client's private key (PEM)");
  app->add_option("--server-name", f->server_name,
                  "TLS: the name to check the server's certificate against (default: the host)");
  app->add_option("--token", f->token,
                  "bearer token (default: the OMNID_TOKEN environment variable)");
}

client::ConnectionOptions ToConnection(const ConnectionFlags& f) {
  client::ConnectionOptions c;
  c.ca_file = f.ca;
  c.cert_file = f.cert;
  c.key_file = f.key;
  c.server_name = f.server_name;
  const char* env = std::getenv("OMNID_TOKEN");
  c.token = !f.token.empty() ? f.token : env ? env : "";
  return c;
}

void AddServerFlags(CLI::App* app, ServerFlags* f) {
  app->add_option("--server", f->server, "HOST:PORT of omnid-server");
  app->add_option("--policy", f->policy, "the policy to run");
  app->add_option("--sampler", f->sampler,
                  "KIND[:STEPS][:euler|heun][:SIGMAS], e.g. ddim:10, consistency:3, flow:3:heun "
                  "(default: the policy's)");
  app->add_option("--image-encoding", f->image_encoding, "raw or png")
      ->check(CLI::IsMember({"raw", "png"}))
      ->capture_default_str();
  app->add_option("--n-obs-steps", f->n_obs_steps, "observation history (0: the policy's)")
      ->check(Integer(0))
      ->capture_default_str();
  app->add_option("--n-action-steps", f->n_action_steps,
                  "actions executed per chunk (0: the chunk's)")
      ->check(Integer(0))
      ->capture_default_str();
  app->add_option("--parallel", f->parallel, "environments (robots) at once")
      ->check(Integer(1))
      ->capture_default_str();
  app->add_option("--episodes", f->episodes, "episodes (per point / variant)")
      ->check(Integer(1))
      ->capture_default_str();
  app->add_flag("--observe-ahead", f->observe_ahead,
                "send each frame a request will read as it is rendered (observe-only, into the "
                "session), so the request carries only its newest frame");
  AddConnectionFlags(app, &f->connection);
}

ServerSourceOptions ToServerSource(const ServerFlags& f) {
  ServerSourceOptions s;
  s.target = f.server;
  s.policy = f.policy;
  s.sampler = f.sampler;
  s.image_encoding = f.image_encoding;
  s.observe_ahead = f.observe_ahead;
  s.connection = ToConnection(f.connection);
  v1::Sampler sampler;
  std::string error;
  if (!ParseSampler(f.sampler, &sampler, &error)) throw std::invalid_argument(error);
  return s;
}

void AddAsyncFlags(CLI::App* app, AsyncFlags* f) {
  app->add_option("--latency", f->latency,
                  "asynchronous execution: fixed:D (D control steps pass between a request's "
                  "observation and its chunk; deterministic), measured[:SCALE] (each request's "
                  "wall-clock latency x SCALE), none (the world waits for the server)")
      ->capture_default_str();
  app->add_option("--async", f->async,
                  "the switch to a new chunk: naive (default), latest_only, average, "
                  "weighted_average, conservative (LeRobot's), ensemble (temporal ensembling), or "
                  "server-side inpaint, rtc, bid");
  app->add_option("--chunk-size-threshold", f->chunk_size_threshold,
                  "LeRobot's: ask when the actions left / chunk size <= this (0: after "
                  "n_action_steps)")
      ->check(Number(0, 1))
      ->capture_default_str();
  app->add_option("--rtc-schedule", f->rtc_schedule,
                  "server-side strategies: the soft mask, exp, linear or hard (default: the "
                  "policy's)")
      ->check(CLI::IsMember({"exp", "linear", "hard"}));
  app->add_option("--beta-max", f->beta_max, "rtc: the guidance weight's ceiling (0: the policy's)")
      ->check(Number(0));
  app->add_option("--candidates", f->candidates,
                  "bid: candidate chunks per request (0: the policy's)")
      ->check(Integer(0));
}

void ApplyAsync(const AsyncFlags& f, RolloutOptions* opt) {
  std::string error;
  if (!ParseLatency(f.latency, &opt->latency, &error)) throw std::invalid_argument(error);
  if (!f.async.empty() && !ParseAsyncStrategy(f.async, &opt->async))
    throw std::invalid_argument("--async: unknown strategy '" + f.async +
                                "' (naive, latest_only, average, weighted_average, conservative, "
                                "ensemble, inpaint, rtc, bid)");
  if (!f.async.empty() && !opt->latency.asynchronous())
    throw std::invalid_argument("--async: needs --latency fixed:D or measured[:SCALE]");
  opt->chunk_size_threshold = f.chunk_size_threshold;
  opt->real_time.schedule = f.rtc_schedule;
  opt->real_time.beta_max = f.beta_max;
  opt->real_time.candidates = f.candidates;
}

void ReportFirstError(const RolloutSummary& s) {
  for (const auto& e : s.episodes) {
    if (!e.error.empty()) {
      std::cerr << "omnid-sim: " << s.failed_with_error
                << " episode(s) failed with an error; first (episode " << e.index
                << "): " << e.error << "\n";
      return;
    }
  }
}

}  // namespace omnid::sim::cli
