#include "config/server_config.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <filesystem>
#include <set>

#include "config/yaml_reader.h"

namespace omnid {
namespace {

namespace fs = std::filesystem;

std::string PluginOf(const std::string& yaml_file, const std::string& what) {
  YamlReader r(yaml_file);
  return r.String(r.root()["plugin"], "plugin");
}

void ParsePolicy(const std::string& path, const std::string& model_repository, PolicyConfig* p) {
  YamlReader r(path);
  const YAML::Node& y = r.root();
  r.OnlyKeys(y, "",
             {"name", "experts", "weights", "profiles", "sampler", "composition", "gate", "gates",
              "n_action_steps", "default_experiment", "description"});
  p->file = path;
  p->name = r.String(y["name"], "name");
  const YAML::Node experts = y["experts"];
  if (!experts || !experts.IsSequence() || experts.size() == 0)
    r.Fail("experts", "a non-empty list of expert names (folders of model_repository)", experts);
  std::set<std::string> seen;
  for (size_t i = 0; i < experts.size(); ++i) {
    const std::string key = "experts[" + std::to_string(i) + "]";
    ExpertRef e;
    std::string model;
    if (experts[i].IsMap()) {
      r.OnlyKeys(experts[i], key, {"name", "model"});
      e.name = r.String(experts[i]["name"], key + ".name");
      model = experts[i]["model"] ? r.String(experts[i]["model"], key + ".model") : e.name;
    } else {
      e.name = model = r.String(experts[i], key);
    }
    if (!seen.insert(e.name).second)
      throw ConfigError(path + ": key '" + key + "': expert '" + e.name + "' listed twice");
    fs::path dir = fs::path(model);
    if (dir.is_relative()) dir = fs::path(model_repository) / dir;
    e.config_path = (dir / "expert.yaml").lexically_normal().string();
    if (!fs::exists(e.config_path))
      throw ConfigError(path + ": key '" + key + "': " + e.config_path + " does not exist");
    e.plugin = PluginOf(e.config_path, "expert");
    p->experts.push_back(std::move(e));
  }
  auto check_names = [&](const WeightMap& w, const std::string& key) {
    for (const auto& [name, value] : w) {
      if (!seen.count(name))
        throw ConfigError(path + ": key '" + key + "." + name + "': no expert named '" + name +
                          "' in this policy");
    }
  };
  if (y["weights"]) {
    p->weights = r.Weights(y["weights"], "weights");
    check_names(p->weights, "weights");
  }
  if (y["profiles"]) {
    if (!y["profiles"].IsMap())
      r.Fail("profiles", "a mapping of profile name to weights", y["profiles"]);
    for (const auto& kv : y["profiles"]) {
      const std::string name = kv.first.as<std::string>();
      p->profiles[name] = r.Weights(kv.second, "profiles." + name);
      check_names(p->profiles[name], "profiles." + name);
    }
  }
  if (y["sampler"]) {
    const YAML::Node s = y["sampler"];
    if (!s.IsMap()) r.Fail("sampler", "a mapping {kind, steps, eta, sigmas, method}", s);
    r.OnlyKeys(s, "sampler", {"kind", "steps", "eta", "sigmas", "method"});
    if (s["kind"]) p->sampler.kind = r.String(s["kind"], "sampler.kind");
    static const std::set<std::string> kinds = {"ddpm", "ddim", "edm", "consistency", "flow"};
    if (!kinds.count(p->sampler.kind))
      r.Fail("sampler.kind", "ddpm or ddim (or edm, consistency, flow)", s["kind"]);
    if (s["steps"]) p->sampler.steps = int(r.Int(s["steps"], "sampler.steps", 1, 100000));
    if (s["eta"]) p->sampler.eta = float(r.Double(s["eta"], "sampler.eta"));
    if (s["sigmas"]) {
      if (!s["sigmas"].IsSequence() || s["sigmas"].size() == 0)
        r.Fail("sampler.sigmas", "a non-empty list of noise levels", s["sigmas"]);
      for (size_t i = 0; i < s["sigmas"].size(); ++i)
        p->sampler.sigmas.push_back(
            r.Double(s["sigmas"][i], "sampler.sigmas[" + std::to_string(i) + "]"));
      if (!s["steps"]) p->sampler.steps = int(p->sampler.sigmas.size());
    }
    if (s["method"]) {
      p->sampler.method = r.String(s["method"], "sampler.method");
      if (p->sampler.method != "euler" && p->sampler.method != "heun")
        r.Fail("sampler.method", "euler or heun", s["method"]);
    }
  }
  if (y["composition"]) {
    p->composition = r.String(y["composition"], "composition");
    if (p->composition != "convex" && p->composition != "linear" && p->composition != "l2")
      r.Fail("composition", "convex, linear or l2", y["composition"]);
  }
  auto add_gate = [&](const YAML::Node& node, const std::string& key) {
    GateRef g;
    g.name = r.String(node, key);
    fs::path dir(g.name);
    if (dir.is_relative()) dir = fs::path(model_repository) / dir;
    g.config_path = (dir / "gate.yaml").lexically_normal().string();
    if (!fs::exists(g.config_path))
      throw ConfigError(path + ": key '" + key + "': " + g.config_path + " does not exist");
    g.plugin = PluginOf(g.config_path, "gate");
    p->gates.push_back(g);
  };
  if (y["gate"] && y["gates"])
    throw ConfigError(path + ": keys 'gate' and 'gates': give one of them");
  if (y["gate"]) add_gate(y["gate"], "gate");
  if (const YAML::Node gs = y["gates"]) {
    if (!gs.IsSequence() || gs.size() == 0) r.Fail("gates", "a non-empty list of gate folders", gs);
    for (size_t i = 0; i < gs.size(); ++i) add_gate(gs[i], "gates[" + std::to_string(i) + "]");
  }
  if (y["n_action_steps"])
    p->n_action_steps = int(r.Int(y["n_action_steps"], "n_action_steps", 1, 100000));
  if (y["default_experiment"])
    p->default_experiment = r.String(y["default_experiment"], "default_experiment");
}

std::vector<std::string> YamlFilesIn(const std::string& dir) {
  std::vector<std::string> out;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const auto ext = entry.path().extension();
    if (entry.is_regular_file() && (ext == ".yaml" || ext == ".yml"))
      out.push_back(entry.path().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

Status LoadPolicyConfig(const std::string& path, const std::string& model_repository,
                        PolicyConfig* out) {
  try {
    ParsePolicy(path, model_repository, out);
  } catch (const ConfigError& e) {
    return InvalidArgument(e.message);
  }
  return Status::Ok();
}

Status LoadServerConfig(const std::string& path, ServerConfig* out) {
  try {
    YamlReader r(path);
    const YAML::Node& y = r.root();
    r.OnlyKeys(y, "",
               {"listen", "metrics_listen", "plugin_dirs", "model_repository", "policies",
                "experiments", "outcomes_db", "batching", "threads", "limits"});
    ServerConfig c;
    c.file = path;
    if (y["listen"]) c.listen = r.String(y["listen"], "listen");
    if (y["metrics_listen"]) c.metrics_listen = r.String(y["metrics_listen"], "metrics_listen");
    if (y["plugin_dirs"]) {
      for (const auto& d : r.Strings(y["plugin_dirs"], "plugin_dirs"))
        c.plugin_dirs.push_back(r.Resolve(d));
    }
    c.model_repository = y["model_repository"] ? r.Path(y["model_repository"], "model_repository")
                                               : r.Resolve("models");
    if (!fs::is_directory(c.model_repository))
      throw ConfigError(path + ": key 'model_repository': " + c.model_repository +
                        " is not a folder");
    if (y["outcomes_db"]) c.outcomes_db = r.Path(y["outcomes_db"], "outcomes_db");
    if (const YAML::Node b = y["batching"]) {
      if (!b.IsMap()) r.Fail("batching", "a mapping", b);
      r.OnlyKeys(b, "batching", {"enabled", "max_batch", "max_delay_us"});
      if (b["enabled"]) c.batching.enabled = r.Bool(b["enabled"], "batching.enabled");
      if (b["max_batch"])
        c.batching.max_batch = int(r.Int(b["max_batch"], "batching.max_batch", 1, 65536));
      if (b["max_delay_us"])
        c.batching.max_delay_us =
            int(r.Int(b["max_delay_us"], "batching.max_delay_us", 0, 10000000));
    }
    if (const YAML::Node t = y["threads"]) {
      if (!t.IsMap()) r.Fail("threads", "a mapping", t);
      r.OnlyKeys(t, "threads", {"preprocess", "encode", "engine"});
      if (t["preprocess"])
        c.threads.preprocess = int(r.Int(t["preprocess"], "threads.preprocess", 1, 256));
      if (t["encode"]) c.threads.encode = int(r.Int(t["encode"], "threads.encode", 0, 64));
      if (t["engine"]) c.threads.engine = int(r.Int(t["engine"], "threads.engine", 1, 64));
    }
    if (const YAML::Node l = y["limits"]) {
      if (!l.IsMap()) r.Fail("limits", "a mapping", l);
      r.OnlyKeys(l, "limits",
                 {"max_request_bytes", "max_views", "max_history", "max_inflight", "max_image_side",
                  "max_sampler_steps", "max_extra_values", "max_request_pixels", "max_string_bytes",
                  "max_queued_bytes", "drain_timeout_s"});
      auto& L = c.limits;
      if (l["max_request_bytes"])
        L.max_request_bytes =
            r.Int(l["max_request_bytes"], "limits.max_request_bytes", 1024, 1ll << 31);
      if (l["max_views"]) L.max_views = int(r.Int(l["max_views"], "limits.max_views", 1, 1024));
      if (l["max_history"])
        L.max_history = int(r.Int(l["max_history"], "limits.max_history", 1, 1024));
      if (l["max_inflight"])
        L.max_inflight = int(r.Int(l["max_inflight"], "limits.max_inflight", 1, 1 << 20));
      if (l["max_image_side"])
        L.max_image_side = int(r.Int(l["max_image_side"], "limits.max_image_side", 8, 1 << 16));
      if (l["max_sampler_steps"])
        L.max_sampler_steps =
            int(r.Int(l["max_sampler_steps"], "limits.max_sampler_steps", 1, 1 << 20));
      if (l["max_extra_values"])
        L.max_extra_values =
            int(r.Int(l["max_extra_values"], "limits.max_extra_values", 0, 1 << 28));
      if (l["max_request_pixels"])
        L.max_request_pixels =
            r.Int(l["max_request_pixels"], "limits.max_request_pixels", 64, 1ll << 34);
      if (l["max_string_bytes"])
        L.max_string_bytes =
            int(r.Int(l["max_string_bytes"], "limits.max_string_bytes", 8, 1 << 20));
      if (l["max_queued_bytes"])
        L.max_queued_bytes =
            r.Int(l["max_queued_bytes"], "limits.max_queued_bytes", 1024, 1ll << 40);
      if (l["drain_timeout_s"])
        L.drain_timeout_s = r.Double(l["drain_timeout_s"], "limits.drain_timeout_s");
    }
    std::vector<std::string> policy_files;
    if (y["policies"]) {
      for (const auto& p : r.Strings(y["policies"], "policies")) {
        const std::string full = r.Resolve(p);
        if (fs::is_directory(full)) {
          for (const auto& f : YamlFilesIn(full)) policy_files.push_back(f);
        } else if (fs::exists(full)) {
          policy_files.push_back(full);
        } else {
          throw ConfigError(path + ": key 'policies': " + full + " does not exist");
        }
      }
    }
    std::set<std::string> names;
    for (const auto& f : policy_files) {
      PolicyConfig pc;
      ParsePolicy(f, c.model_repository, &pc);
      if (!names.insert(pc.name).second)
        throw ConfigError(f + ": key 'name': policy '" + pc.name + "' is defined twice");
      c.policies.push_back(std::move(pc));
    }
    if (y["experiments"]) {
      for (const auto& p : r.Strings(y["experiments"], "experiments")) {
        const std::string full = r.Resolve(p);
        if (fs::is_directory(full)) {
          for (const auto& f : YamlFilesIn(full)) c.experiment_files.push_back(f);
        } else {
          c.experiment_files.push_back(full);
        }
      }
    }
    *out = std::move(c);
  } catch (const ConfigError& e) {
    return InvalidArgument(e.message);
  }
  return Status::Ok();
}

}  // namespace omnid
