// Experiment configuration files (experiments/*.yaml): arms, splits and bandit modes.
#include <cmath>

#include "config/yaml_reader.h"
#include "experiment/experiment.h"

namespace omnid {
namespace {

std::vector<ArmConfig> ParseArms(const YamlReader& r) {
  const YAML::Node arms = r.root()["arms"];
  if (!arms || !arms.IsMap() || arms.size() < 2)
    r.Fail("arms", "a mapping of at least two arms", arms);
  std::vector<ArmConfig> out;
  for (const auto& kv : arms) {
    ArmConfig a;
    a.name = r.Key(kv.first, "arms");
    const std::string key = "arms." + a.name;
    const YAML::Node& n = kv.second;
    if (!n.IsMap()) r.Fail(key, "a mapping with weights, profile or gate", n);
    r.OnlyKeys(n, key, {"weights", "profile", "gate", "split"});
    const int kinds = int(bool(n["weights"])) + int(bool(n["profile"])) + int(bool(n["gate"]));
    if (kinds != 1) r.Fail(key, "exactly one of weights, profile or gate", n);
    if (n["weights"]) a.weights = r.Weights(n["weights"], key + ".weights");
    if (n["profile"]) a.profile = r.String(n["profile"], key + ".profile");
    if (n["gate"]) a.gate = r.Bool(n["gate"], key + ".gate");
    if (n["gate"] && !a.gate) r.Fail(key + ".gate", "true", n["gate"]);
    if (n["split"]) a.split = r.Double(n["split"], key + ".split");
    out.push_back(a);
  }
  return out;
}

// split: {arm: percent, ...} at the top level (an alternative to per-arm splits); all-zero splits
// become equal shares; otherwise they must sum to 100.
void ParseSplits(const YamlReader& r, ExperimentConfig* c) {
  const std::string& path = r.file();
  if (const YAML::Node split = r.root()["split"]) {
    if (!split.IsMap()) r.Fail("split", "a mapping of arm name to percent", split);
    for (const auto& kv : split) {
      const std::string name = r.Key(kv.first, "split");
      auto it = std::find_if(c->arms.begin(), c->arms.end(),
                             [&](const ArmConfig& a) { return a.name == name; });
      if (it == c->arms.end())
        throw ConfigError(path + ": key 'split." + name + "': no arm named '" + name + "'");
      it->split = r.Double(kv.second, "split." + name);
    }
  }
  double total = 0;
  for (const auto& a : c->arms) {
    if (a.split < 0)
      throw ConfigError(path + ": key 'arms." + a.name + ".split': must be non-negative");
    total += a.split;
  }
  if (total == 0) {
    for (auto& a : c->arms) a.split = 100.0 / double(c->arms.size());
  } else if (std::abs(total - 100.0) > 1e-6) {
    throw ConfigError(path + ": key 'split': the arms' splits sum to " + std::to_string(total) +
                      ", expected 100");
  }
}

void ParseModes(const YamlReader& r, ExperimentConfig* c) {
  const YAML::Node& y = r.root();
  if (y["assignment"]) {
    const std::string a = r.String(y["assignment"], "assignment");
    if (a == "sticky")
      c->assignment = AssignmentKind::kSticky;
    else if (a == "per_episode")
      c->assignment = AssignmentKind::kPerEpisode;
    else
      r.Fail("assignment", "sticky or per_episode", y["assignment"]);
  }
  if (y["mode"]) {
    const std::string m = r.String(y["mode"], "mode");
    if (m == "fixed")
      c->mode = BanditMode::kFixed;
    else if (m == "thompson")
      c->mode = BanditMode::kThompson;
    else if (m == "epsilon_greedy")
      c->mode = BanditMode::kEpsilonGreedy;
    else
      r.Fail("mode", "fixed, thompson or epsilon_greedy", y["mode"]);
  }
  if (y["epsilon"]) c->epsilon = r.Double(y["epsilon"], "epsilon");
  if (y["min_exploration"]) c->min_exploration = r.Double(y["min_exploration"], "min_exploration");
  if (c->epsilon < 0 || c->epsilon > 1) r.Fail("epsilon", "a number in [0, 1]", y["epsilon"]);
  if (c->min_exploration < 0 || c->min_exploration * double(c->arms.size()) > 1)
    r.Fail("min_exploration", "a share in [0, 1/arms]", y["min_exploration"]);
}

}  // namespace

Status LoadExperimentConfig(const std::string& path, ExperimentConfig* out) {
  try {
    YamlReader r(path);
    const YAML::Node& y = r.root();
    r.OnlyKeys(y, "",
               {"name", "policy", "salt", "arms", "split", "control", "assignment", "mode",
                "epsilon", "min_exploration", "description"});
    ExperimentConfig c;
    c.file = path;
    c.name = r.String(y["name"], "name");
    c.policy = r.String(y["policy"], "policy");
    c.salt = y["salt"] ? r.String(y["salt"], "salt") : c.name;
    c.arms = ParseArms(r);
    ParseSplits(r, &c);
    c.control = y["control"] ? r.String(y["control"], "control") : c.arms[0].name;
    if (std::none_of(c.arms.begin(), c.arms.end(),
                     [&](const ArmConfig& a) { return a.name == c.control; }))
      throw ConfigError(path + ": key 'control': no arm named '" + c.control + "'");
    ParseModes(r, &c);
    *out = std::move(c);
  } catch (const ConfigError& e) {
    return InvalidArgument(e.message);
  } catch (const YAML::Exception& e) {  // what the typed readers did not foresee
    return InvalidArgument(path + ": malformed: " + e.what());
  }
  return Status::Ok();
}

}  // namespace omnid
