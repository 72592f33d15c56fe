#include "experiment/experiment.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <tuple>

#include "common/escape.h"
#include "config/yaml_reader.h"

namespace omnid {
namespace {

// Wilson score interval for k successes in n trials, 95%.
std::pair<double, double> Wilson(int64_t k, int64_t n) {
  if (n == 0) return {0.0, 1.0};
  const double z = 1.959963984540054, p = double(k) / double(n), z2 = z * z, nn = double(n);
  const double centre = (p + z2 / (2 * nn)) / (1 + z2 / nn);
  const double half = z * std::sqrt(p * (1 - p) / nn + z2 / (4 * nn * nn)) / (1 + z2 / nn);
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

// Two-sided p-value of the pooled two-proportion z-test.
double TwoProportionP(int64_t k1, int64_t n1, int64_t k2, int64_t n2) {
  if (n1 == 0 || n2 == 0) return 1.0;
  const double p = double(k1 + k2) / double(n1 + n2);
  const double se = std::sqrt(p * (1 - p) * (1.0 / double(n1) + 1.0 / double(n2)));
  if (se == 0) return 1.0;
  const double z = (double(k1) / double(n1) - double(k2) / double(n2)) / se;
  return std::erfc(std::abs(z) / std::sqrt(2.0));
}

// Gamma(shape, 1) by Marsaglia-Tsang; Beta from two gammas.
double Gamma(double shape, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> uni(1e-12, 1.0);
  std::normal_distribution<double> norm;
  if (shape < 1.0) return Gamma(shape + 1.0, rng) * std::pow(uni(rng), 1.0 / shape);
  const double d = shape - 1.0 / 3.0, c = 1.0 / std::sqrt(9.0 * d);
  for (;;) {
    double x, v;
    do {
      x = norm(rng);
      v = 1.0 + c * x;
    } while (v <= 0);
    v = v * v * v;
    const double u = uni(rng);
    if (std::log(u) < 0.5 * x * x + d - d * v + d * std::log(v)) return d * v;
  }
}

double Beta(double a, double b, std::mt19937_64& rng) {
  const double x = Gamma(a, rng), y = Gamma(b, rng);
  return x / (x + y);
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, size_t(q * double(v.size() - 1) + 0.5))];
}

constexpr size_t kLatencyWindow = 2048;

}  // namespace

uint64_t StableHash(const std::string& s) {
  uint64_t h = 14695981039346656037ull;  // FNV-1a 64 offset basis
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

int ChooseArm(BanditMode mode, const std::vector<ArmStats>& stats, double epsilon,
              double min_exploration, std::mt19937_64& rng) {
  const int n = int(stats.size());
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  // Every arm keeps a floor of min_exploration of new episodes, whatever the posterior says.
  if (uni(rng) < min_exploration * double(n)) return int(rng() % uint64_t(n));
  if (mode == BanditMode::kEpsilonGreedy) {
    if (uni(rng) < epsilon) return int(rng() % uint64_t(n));
    int best = 0;
    double best_rate = -1;
    for (int i = 0; i < n; ++i) {
      // Unplayed arms first, so each arm is tried before exploitation starts.
      const double rate = stats[size_t(i)].episodes == 0 ? 2.0
                                                         : double(stats[size_t(i)].successes) /
                                                               double(stats[size_t(i)].episodes);
      if (rate > best_rate) best = i, best_rate = rate;
    }
    return best;
  }
  int best = 0;
  double best_draw = -1;
  for (int i = 0; i < n; ++i) {
    const ArmStats& s = stats[size_t(i)];
    const double draw =
        Beta(1.0 + double(s.successes), 1.0 + double(s.episodes - s.successes), rng);
    if (draw > best_draw) best = i, best_draw = draw;
  }
  return best;
}

Experiment::Experiment(ExperimentConfig config, std::shared_ptr<Policy> policy,
                       ExperimentLimits limits, Metrics* metrics)
    : config_(std::move(config)),
      policy_(std::move(policy)),
      limits_(limits),
      metrics_(metrics),
      rng_(StableHash(config_.salt)) {
  const size_t n = config_.arms.size();
  stats_.resize(n);
  latency_ms_.resize(n);
  latency_next_.resize(n, 0);
  arm_weights_.resize(n);
  control_ = ArmIndex(config_.control);
}

int Experiment::ArmIndex(const std::string& name) const {
  for (size_t i = 0; i < config_.arms.size(); ++i) {
    if (config_.arms[i].name == name) return int(i);
  }
  return -1;
}

Status Experiment::Validate() const {
  const std::string where = config_.file + ": ";
  auto* self = const_cast<Experiment*>(this);
  for (size_t i = 0; i < config_.arms.size(); ++i) {
    const ArmConfig& a = config_.arms[i];
    const std::string key = "arms." + a.name;
    if (!a.weights.empty()) {
      if (Status s = WeightsFromMap(*policy_, a.weights, policy_->composition(),
                                    where + "key '" + key + ".weights'", &self->arm_weights_[i]);
          !s.ok())
        return s;
    } else if (!a.profile.empty()) {
      auto it = policy_->profiles().find(a.profile);
      if (it == policy_->profiles().end())
        return InvalidArgument(where + "key '" + key + ".profile': policy '" + policy_->name() +
                               "' has no profile '" + a.profile + "'");
      self->arm_weights_[i] = it->second;
    } else if (a.gate && policy_->gates().empty()) {
      return InvalidArgument(where + "key '" + key + ".gate': policy '" + policy_->name() +
                             "' has no gate");
    }
  }
  return Status::Ok();
}

std::vector<float> Experiment::ArmWeights(int arm) const {
  return arm_weights_[size_t(arm)];
}

void Experiment::EvictIdle(std::chrono::steady_clock::time_point now) {
  const auto idle = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(limits_.episode_idle_s));
  int n = 0;
  while (!lru_.empty() && now - lru_.back().used > idle) {
    index_.erase(lru_.back().key);
    lru_.pop_back();
    ++n;
  }
  if (n > 0 && metrics_) metrics_->Evicted("experiment_episode", "ttl", n);
}

bool Experiment::CachedArm(const Key& key, int* arm) {
  const auto now = std::chrono::steady_clock::now();
  EvictIdle(now);
  auto it = index_.find(key);
  if (it == index_.end()) return false;
  it->second->used = now;
  lru_.splice(lru_.begin(), lru_, it->second);
  *arm = it->second->arm;
  return true;
}

void Experiment::Remember(const Key& key, int arm) {
  lru_.push_front({key, arm, std::chrono::steady_clock::now()});
  index_[key] = lru_.begin();
  int n = 0;
  while (lru_.size() > limits_.max_episodes) {
    index_.erase(lru_.back().key);
    lru_.pop_back();
    ++n;
  }
  if (n > 0 && metrics_) metrics_->Evicted("experiment_episode", "lru", n);
}

int Experiment::ChooseNew(const std::string& robot_id, const std::string& episode_id) {
  if (config_.mode != BanditMode::kFixed)
    return ChooseArm(config_.mode, stats_, config_.epsilon, config_.min_exploration, rng_);
  const std::string h =
      config_.salt + "\x1f" + robot_id +
      (config_.assignment == AssignmentKind::kPerEpisode ? "\x1f" + episode_id : "");
  const double bucket = double(StableHash(h) % 1000000ull) / 10000.0;  // [0, 100)
  double acc = 0;
  for (size_t i = 0; i < config_.arms.size(); ++i) {
    acc += config_.arms[i].split;
    if (bucket < acc) return int(i);
  }
  return int(config_.arms.size()) - 1;
}

Status Experiment::Assign(const std::string& robot_id, const std::string& episode_id,
                          OutcomeStore* store, int* arm) {
  if (robot_id.empty())
    return InvalidArgument("robot_id: required to join experiment '" + config_.name + "'");
  const Key key{robot_id, episode_id};
  bool stale = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (CachedArm(key, arm)) return Status::Ok();
    // Bandits choose from every replica's outcomes, at most refresh_s old.
    stale = config_.mode != BanditMode::kFixed && store->shared() &&
            std::chrono::steady_clock::now() - refreshed_ >
                std::chrono::duration<double>(limits_.refresh_s);
  }
  std::string stored;
  if (Status s = store->Lookup(config_.name, robot_id, episode_id, &stored); !s.ok()) return s;
  if (stored.empty()) {
    if (stale)
      if (Status s = Refresh(store); !s.ok()) return s;
    int chosen = 0;
    {
      std::lock_guard<std::mutex> lock(mu_);
      chosen = ChooseNew(robot_id, episode_id);
    }
    if (Status s = store->Assign(
            {config_.name, robot_id, episode_id, config_.arms[size_t(chosen)].name}, &stored);
        !s.ok())
      return s;
    std::lock_guard<std::mutex> lock(mu_);
    if (stored == config_.arms[size_t(chosen)].name) {
      stats_[size_t(chosen)].assigned += 1;
      const double now =
          std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch())
              .count();
      history_.emplace_back(now, chosen);
      if (history_.size() > kHistory) history_.pop_front();
    }
  }
  std::lock_guard<std::mutex> lock(mu_);
  int a = ArmIndex(stored);
  if (a < 0) a = ChooseNew(robot_id, episode_id);  // an arm removed from the config since
  Remember(key, a);
  *arm = a;
  return Status::Ok();
}

std::vector<std::pair<double, int>> Experiment::AssignmentHistory() const {
  std::lock_guard<std::mutex> lock(mu_);
  return {history_.begin(), history_.end()};
}

size_t Experiment::cached_episodes() const {
  std::lock_guard<std::mutex> lock(mu_);
  return lru_.size();
}

void Experiment::RecordLatency(int arm, double ms) {
  std::lock_guard<std::mutex> lock(mu_);
  auto& ring = latency_ms_[size_t(arm)];
  if (ring.size() < kLatencyWindow) {
    ring.push_back(ms);
  } else {
    ring[latency_next_[size_t(arm)]++ % kLatencyWindow] = ms;
  }
}

Status Experiment::Report(const OutcomeReport& r, OutcomeStore* store, OutcomeAck* out, int* arm) {
  if (r.robot_id.empty()) return InvalidArgument("robot_id: required");
  if (!std::isfinite(r.reward) || r.reward < 0 || r.reward > 1)
    return InvalidArgument("reward: expected a value in [0, 1], got " + std::to_string(r.reward));
  for (const auto& [k, v] : r.metrics) {
    if (!std::isfinite(v)) return InvalidArgument("metrics[\"" + k + "\"]: non-finite value");
  }
  int a = -1;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!CachedArm({r.robot_id, r.episode_id}, &a)) a = -1;
  }
  if (a < 0) {  // not in this replica's cache: the store knows every replica's assignments
    std::string stored;
    if (Status s = store->Lookup(config_.name, r.robot_id, r.episode_id, &stored); !s.ok())
      return s;
    a = ArmIndex(stored);
  }
  if (a < 0)
    return Status(StatusCode::kFailedPrecondition,
                  "episode '" + r.episode_id + "' of robot '" + r.robot_id +
                      "' never requested an arm of experiment '" + config_.name + "'");
  std::string metrics = "{";
  for (const auto& [k, v] : r.metrics) {
    if (metrics.size() > 1) metrics += ',';
    metrics.append(JsonString(k)).append(":").append(std::to_string(v));
  }
  metrics += "}";
  bool duplicate = false;
  StoredOutcome o{config_.name, r.robot_id, r.episode_id, config_.arms[size_t(a)].name,
                  r.success,    r.reward};
  if (Status s = store->Record(o, metrics, &duplicate); !s.ok())
    return s;  // committed before counted
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!duplicate) {
      stats_[size_t(a)].episodes += 1;
      stats_[size_t(a)].successes += r.success ? 1 : 0;
      stats_[size_t(a)].reward_sum += r.reward;
    }
  }
  out->duplicate = duplicate;
  out->arm = config_.arms[size_t(a)].name;
  *arm = a;
  return Status::Ok();
}

void Experiment::ApplyTotals(const std::map<std::string, ArmTotals>& totals) {
  for (size_t i = 0; i < config_.arms.size(); ++i) {
    auto it = totals.find(config_.arms[i].name);  // arms removed since are left out
    const ArmTotals t = it == totals.end() ? ArmTotals{} : it->second;
    stats_[i] = ArmStats{t.episodes, t.successes, t.reward_sum, t.assigned};
  }
  refreshed_ = std::chrono::steady_clock::now();
}

Status Experiment::Refresh(OutcomeStore* store) {
  std::map<std::string, ArmTotals> totals;  // read without the lock (a store round trip)
  if (Status s = store->Totals(config_.name, &totals); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mu_);
  ApplyTotals(totals);
  return Status::Ok();
}

ExperimentSummary Experiment::Summary() const {
  std::lock_guard<std::mutex> lock(mu_);
  ExperimentSummary r;
  r.name = config_.name;
  r.policy = config_.policy;
  r.mode = config_.mode == BanditMode::kFixed      ? "fixed"
           : config_.mode == BanditMode::kThompson ? "thompson"
                                                   : "epsilon_greedy";
  r.control_arm = config_.control;
  int64_t assigned = 0;
  for (const auto& s : stats_) assigned += s.assigned;
  const ArmStats& c = stats_[size_t(control_)];
  for (size_t i = 0; i < config_.arms.size(); ++i) {
    const ArmStats& s = stats_[i];
    ArmSummary& a = r.arms.emplace_back();
    a.name = config_.arms[i].name;
    a.episodes = s.episodes;
    a.successes = s.successes;
    a.success_rate = s.episodes ? double(s.successes) / double(s.episodes) : 0.0;
    std::tie(a.ci95_low, a.ci95_high) = Wilson(s.successes, s.episodes);
    a.mean_reward = s.episodes ? s.reward_sum / double(s.episodes) : 0.0;
    a.traffic_share = assigned ? double(s.assigned) / double(assigned) : 0.0;
    a.latency_p50_ms = Percentile(latency_ms_[i], 0.50);
    a.latency_p95_ms = Percentile(latency_ms_[i], 0.95);
    a.p_value_vs_control =
        int(i) == control_ ? 1.0 : TwoProportionP(s.successes, s.episodes, c.successes, c.episodes);
    const auto& w = arm_weights_[i];
    for (size_t e = 0; e < w.size(); ++e) a.weights[policy_->expert(e).name()] = w[e];
  }
  return r;
}

Status ExperimentRegistry::Create(const std::vector<std::string>& files,
                                  std::shared_ptr<OutcomeStore> store,
                                  const std::map<std::string, std::shared_ptr<Policy>>& policies,
                                  Metrics* metrics, std::unique_ptr<ExperimentRegistry>* out,
                                  ExperimentLimits limits) {
  auto reg = std::make_unique<ExperimentRegistry>();
  reg->metrics_ = metrics;
  reg->store_ = std::move(store);
  if (!files.empty() && reg->store_ == nullptr)
    return Internal("experiments need an outcome store");
  for (const auto& f : files) {
    ExperimentConfig c;
    if (Status s = LoadExperimentConfig(f, &c); !s.ok()) return s;
    auto it = policies.find(c.policy);
    if (it == policies.end())
      return InvalidArgument(f + ": key 'policy': no policy named '" + c.policy + "'");
    if (reg->experiments_.count(c.name))
      return InvalidArgument(f + ": key 'name': experiment '" + c.name + "' is defined twice");
    auto e = std::make_unique<Experiment>(c, it->second, limits, metrics);
    if (Status s = e->Validate(); !s.ok()) return s;
    if (Status s = e->Refresh(reg->store_.get()); !s.ok()) return s;
    reg->experiments_[c.name] = std::move(e);
  }
  for (const auto& [name, p] : policies) {
    const std::string& d = p->config().default_experiment;
    if (d.empty()) continue;
    auto it = reg->experiments_.find(d);
    if (it == reg->experiments_.end())
      return InvalidArgument(p->config().file +
                             ": key 'default_experiment': no experiment named '" + d + "'");
    if (it->second->config().policy != name)
      return InvalidArgument(p->config().file + ": key 'default_experiment': experiment '" + d +
                             "' is for policy '" + it->second->config().policy + "'");
  }
  *out = std::move(reg);
  return Status::Ok();
}

Status ExperimentRegistry::ResolveArm(const Policy& policy, const std::string& requested,
                                      const std::string& robot_id, const std::string& episode_id,
                                      ArmChoice* out) {
  const std::string name = !requested.empty() ? requested : policy.config().default_experiment;
  if (name.empty()) return Status::Ok();
  auto it = experiments_.find(name);
  if (it == experiments_.end()) return NotFound("experiment: no experiment named '" + name + "'");
  Experiment& e = *it->second;
  if (e.config().policy != policy.name())
    return InvalidArgument("experiment: '" + name + "' is an experiment of policy '" +
                           e.config().policy + "', not of '" + policy.name() + "'");
  int a = 0;
  if (Status s = e.Assign(robot_id, episode_id, store_.get(), &a); !s.ok()) return s;
  out->in_arm = true;
  out->gate = e.config().arms[size_t(a)].gate;
  out->weights = e.ArmWeights(a);
  out->experiment = name;
  out->arm = e.config().arms[size_t(a)].name;
  metrics_->ExperimentRequest(name, out->arm);
  return Status::Ok();
}

void ExperimentRegistry::RecordLatency(const std::string& experiment, const std::string& arm,
                                       double ms) {
  auto it = experiments_.find(experiment);
  if (it == experiments_.end()) return;
  const int a = it->second->ArmIndex(arm);
  if (a >= 0) it->second->RecordLatency(a, ms);
}

Status ExperimentRegistry::ReportOutcome(const OutcomeReport& r, OutcomeAck* out) {
  auto it = experiments_.find(r.experiment);
  if (it == experiments_.end())
    return NotFound("experiment: no experiment named '" + r.experiment + "'");
  int arm = 0;
  if (Status s = it->second->Report(r, store_.get(), out, &arm); !s.ok()) return s;
  if (!out->duplicate) metrics_->ExperimentOutcome(r.experiment, out->arm, r.success, r.reward);
  return Status::Ok();
}

std::vector<std::string> ExperimentRegistry::Names() const {
  std::vector<std::string> out;
  for (const auto& [name, e] : experiments_) out.push_back(name);
  return out;
}

bool ExperimentRegistry::History(const std::string& name, std::vector<std::string>* arms,
                                 std::vector<std::pair<double, int>>* history) const {
  auto it = experiments_.find(name);
  if (it == experiments_.end()) return false;
  arms->clear();
  for (const auto& a : it->second->config().arms) arms->push_back(a.name);
  *history = it->second->AssignmentHistory();
  return true;
}

Status ExperimentRegistry::GetExperiment(const std::string& name, ExperimentSummary* out) {
  auto it = experiments_.find(name);
  if (it == experiments_.end()) return NotFound("experiment: no experiment named '" + name + "'");
  if (Status s = it->second->Refresh(store_.get()); !s.ok()) return s;  // every replica's outcomes
  *out = it->second->Summary();
  return Status::Ok();
}

}  // namespace omnid
