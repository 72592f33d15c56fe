// omnid-sim sweep: every weight point on the same seeds through the server.
#include <chrono>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "omnid/sim/pictures.h"
#include "omnid/sim/sweep.h"
#include "options.h"

namespace omnid::sim::cli {
namespace {
using nlohmann::json;

struct SweepFlags {
  EnvFlags env;
  ServerFlags server;
  AsyncFlags async;
  std::string experts, csv = "sweep.csv", png = "sweep.png";
  double grid = 0.1;
};

std::vector<std::string> SplitList(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string item; std::getline(in, item, ',');)
    if (!item.empty()) out.push_back(item);
  return out;
}

void PrintProgress(const SweepResult& r, const std::vector<std::string>& experts, size_t done,
                   size_t total, double elapsed) {
  std::string w;
  for (const auto& e : experts)
    w += (w.empty() ? "" : " ") + e + "=" + std::to_string(r.weights.at(e)).substr(0, 4);
  std::cerr << "[" << done << "/" << total << "] " << r.variant << " " << w << "  success "
            << r.summary.successes << "/" << r.summary.episodes.size() << " [" << std::fixed
            << std::setprecision(2) << r.summary.wilson_low << ", " << r.summary.wilson_high
            << "]  " << std::setprecision(0) << elapsed << " s, ~"
            << elapsed / double(done) * double(total - done) << " s left" << std::endl;
}

// The best point of each variant.
json Best(const std::vector<std::string>& variants, const std::vector<SweepResult>& results) {
  json best = json::object();
  for (const std::string& variant : variants) {
    const SweepResult* b = nullptr;
    for (const auto& r : results)
      if (r.variant == variant &&
          (b == nullptr || r.summary.success_rate > b->summary.success_rate))
        b = &r;
    best[variant] = {{"weights", b->weights},
                     {"success_rate", b->summary.success_rate},
                     {"wilson95", {b->summary.wilson_low, b->summary.wilson_high}}};
  }
  return best;
}

int Sweep(const SweepFlags& f) {
  ServerSourceOptions server = ToServerSource(f.server);
  if (server.target.empty() || server.policy.empty())
    throw std::invalid_argument("sweep needs --server HOST:PORT and --policy P");
  const std::vector<std::string> experts = SplitList(f.experts);
  std::string error;
  const std::vector<WeightPoint> grid = WeightGrid(experts, f.grid, &error);
  if (grid.empty()) throw std::invalid_argument(error);
  const std::vector<std::string> variants = SplitList(f.env.variant);
  if (variants.empty()) throw std::invalid_argument("--variant: expected a list of variants");
  ServerPolicyFacts facts;
  if (!MakeServerSourceFactory(server, &error, &facts)) throw std::invalid_argument(error);
  RolloutOptions opt;
  opt.episodes = f.server.episodes;
  opt.seed = f.env.seed;
  opt.parallel = f.server.parallel;
  opt.n_obs_steps = f.server.n_obs_steps > 0 ? f.server.n_obs_steps : facts.n_obs_steps;
  opt.n_action_steps = f.server.n_action_steps;
  opt.progress = false;
  ApplyAsync(f.async, &opt);

  std::vector<SweepResult> results;
  const size_t total = grid.size() * variants.size();
  const auto t0 = std::chrono::steady_clock::now();
  for (const std::string& variant : variants) {
    EnvFlags one = f.env;
    one.variant = variant;
    EnvConfig env = ToEnvConfig(one);
    AskedFor(facts, &env);
    for (const WeightPoint& point : grid) {
      server.weights = point;
      auto factory = MakeServerSourceFactory(server, &error);
      if (!factory) throw std::runtime_error(error);
      results.push_back({variant, point, RunRollouts(env, factory, opt)});
      ReportFirstError(results.back().summary);
      PrintProgress(results.back(), experts, results.size(), total,
                    std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
  }
  if (!WriteSweepCsv(f.csv, experts, results, &error)) throw std::runtime_error(error);
  const std::string title = server.policy + " on " + f.env.task + ", " +
                            std::to_string(opt.episodes) + " episodes per point (seed " +
                            std::to_string(opt.seed) + ")";
  if (!WritePng(f.png, PlotSweep(experts, results, title)))
    throw std::runtime_error("cannot write " + f.png);
  std::cout << json({{"csv", f.csv},
                     {"png", f.png},
                     {"points", results.size()},
                     {"best", Best(variants, results)}})
                   .dump(2)
            << std::endl;
  return 0;
}

}  // namespace

void AddSweep(CLI::App* app, Command* run) {
  auto f = std::make_shared<SweepFlags>();
  CLI::App* sub =
      app->add_subcommand("sweep", "Every weight point on the same seeds through the server");
  AddEnvFlags(sub, &f->env);
  AddServerFlags(sub, &f->server);
  AddAsyncFlags(sub, &f->async);
  sub->add_option("--experts", f->experts, "A,B[,C]");
  sub->add_option("--grid", f->grid, "weight step")->capture_default_str();
  sub->add_option("--csv", f->csv, "FILE.csv")->capture_default_str();
  sub->add_option("--png", f->png, "FILE.png")->capture_default_str();
  OnChosen<SweepFlags>(sub, run, f, Sweep);
}

}  // namespace omnid::sim::cli
