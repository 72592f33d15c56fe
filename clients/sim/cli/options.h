// omnid-sim's command line: typed CLI11 option groups shared by the subcommands, each declared
// once with its one default, and their conversion into the library's configuration structs.
#pragma once

#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "omnid/sim/env.h"
#include "omnid/sim/rollout.h"
#include "omnid/sim/server_source.h"
#include "policy_client.h"

namespace omnid::sim::cli {

// A subcommand's body, run after parsing; returns the exit status. Throwing
// std::invalid_argument is a command-line error (exit 2), anything else exit 1.
using Command = std::function<int()>;

// The scene: task, variant, cameras, robot, seeds.
struct EnvFlags {
  std::string task;
  std::string variant = "nominal";
  std::string dead_cameras;
  std::string camera_size;
  std::string robot = "gripper";
  std::string randomize;
  std::uint64_t seed = 0;
  int image_size = 84;
  bool masks = false;
  bool quiet = false;
};
void AddEnvFlags(CLI::App* app, EnvFlags* f);
// Checks every field (naming it) and builds the environment's configuration; `demos` adds the
// demonstration-only rules.
EnvConfig ToEnvConfig(const EnvFlags& f, bool demos = false);

// TLS and the bearer token.
struct ConnectionFlags {
  std::string ca, cert, key, server_name, token;
};
void AddConnectionFlags(CLI::App* app, ConnectionFlags* f);
// The token falls back to $OMNID_TOKEN.
client::ConnectionOptions ToConnection(const ConnectionFlags& f);

// The server, the policy and how it is asked; also the episodes and their parallelism.
struct ServerFlags {
  std::string server, policy, sampler, image_encoding = "raw";
  int n_obs_steps = 0;  // 0: the policy's
  int n_action_steps = 0;
  int parallel = 1;
  int episodes = 10;
  bool observe_ahead = false;
  ConnectionFlags connection;
};
void AddServerFlags(CLI::App* app, ServerFlags* f);
// The source options for `f`; a bad --sampler is a command-line error.
ServerSourceOptions ToServerSource(const ServerFlags& f);

// Asynchronous execution (real time).
struct AsyncFlags {
  std::string latency = "none";
  std::string async;
  std::string rtc_schedule;
  double chunk_size_threshold = 0;
  double beta_max = 0;
  int candidates = 0;
};
void AddAsyncFlags(CLI::App* app, AsyncFlags* f);
void ApplyAsync(const AsyncFlags& f, RolloutOptions* opt);

// Prints the first episode error, so that a broken renderer or source is not only a count.
void ReportFirstError(const RolloutSummary& s);

// Validators whose refusal says what was expected: an integer in [lo, hi], a number in [lo, hi].
CLI::Validator Integer(long long lo, long long hi = 1LL << 53);
CLI::Validator Number(double lo, double hi = 1e300);

// The subcommands; each registers its options on `app` and sets `*run` when chosen.
void AddDemos(CLI::App* app, Command* run);
void AddRollout(CLI::App* app, Command* run);
void AddRender(CLI::App* app, Command* run);
void AddSweep(CLI::App* app, Command* run);
void AddAb(CLI::App* app, Command* run);

// `sub`'s callback sets `*run` to `body` over flags owned by `owner` (kept alive with it).
template <class Flags>
void OnChosen(CLI::App* sub, Command* run, std::shared_ptr<Flags> owner,
              std::function<int(const Flags&)> body) {
  sub->callback([run, owner, body] { *run = [owner, body] { return body(*owner); }; });
}

}  // namespace omnid::sim::cli
