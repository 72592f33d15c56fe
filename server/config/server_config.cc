#include "config/server_config.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <filesystem>
#include <set>

#include "config/yaml_reader.h"

namespace omnid {
namespace {

namespace fs = std::filesystem;

// Non-throwing file checks: a name the OS refuses (too long, bad bytes) is
// "does not exist" for the caller's ConfigError, never a filesystem_error.
bool Exists(const std::string& path) {
  std::error_code ec;
  return fs::exists(path, ec) && !ec;
}

bool IsDirectory(const std::string& path) {
  std::error_code ec;
  return fs::is_directory(path, ec) && !ec;
}

std::string PluginOf(const std::string& yaml_file, const std::string& what) {
  YamlReader r(yaml_file);
  return r.String(r.root()["plugin"], "plugin");
}

std::vector<ExpertRef> ParseExperts(const YamlReader& r, const std::string& model_repository,
                                    std::set<std::string>* seen) {
  const YAML::Node experts = r.root()["experts"];
  if (!experts || !experts.IsSequence() || experts.size() == 0)
    r.Fail("experts", "a non-empty list of expert names (folders of model_repository)", experts);
  std::vector<ExpertRef> out;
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
    if (!seen->insert(e.name).second)
      throw ConfigError(r.file() + ": key '" + key + "': expert '" + e.name + "' listed twice");
    fs::path dir = fs::path(model);
    if (dir.is_relative()) dir = fs::path(model_repository) / dir;
    e.config_path = (dir / "expert.yaml").lexically_normal().string();
    if (!Exists(e.config_path))
      throw ConfigError(r.file() + ": key '" + key + "': " + e.config_path + " does not exist");
    e.plugin = PluginOf(e.config_path, "expert");
    out.push_back(std::move(e));
  }
  return out;
}

void ParseSampler(const YamlReader& r, const YAML::Node& s, SamplerConfig* c) {
  if (!s.IsMap()) r.Fail("sampler", "a mapping {kind, steps, eta, sigmas, method, candidates}", s);
  r.OnlyKeys(s, "sampler", {"kind", "steps", "eta", "sigmas", "method", "candidates"});
  if (s["candidates"]) c->candidates = int(r.Int(s["candidates"], "sampler.candidates", 1, 64));
  if (s["kind"]) c->kind = r.String(s["kind"], "sampler.kind");
  static const std::set<std::string> kinds = {"ddpm", "ddim", "edm", "consistency", "flow"};
  if (!kinds.count(c->kind))
    r.Fail("sampler.kind", "ddpm or ddim (or edm, consistency, flow)", s["kind"]);
  if (s["steps"]) c->steps = int(r.Int(s["steps"], "sampler.steps", 1, 100000));
  if (s["eta"]) c->eta = float(r.Double(s["eta"], "sampler.eta"));
  if (s["sigmas"]) {
    if (!s["sigmas"].IsSequence() || s["sigmas"].size() == 0)
      r.Fail("sampler.sigmas", "a non-empty list of noise levels", s["sigmas"]);
    for (size_t i = 0; i < s["sigmas"].size(); ++i)
      c->sigmas.push_back(r.Double(s["sigmas"][i], "sampler.sigmas[" + std::to_string(i) + "]"));
    if (!s["steps"]) c->steps = int(c->sigmas.size());
  }
  if (s["method"]) {
    c->method = r.String(s["method"], "sampler.method");
    if (c->method != "euler" && c->method != "heun")
      r.Fail("sampler.method", "euler or heun", s["method"]);
  }
}

void ParseRealTime(const YamlReader& r, const YAML::Node& y, RealTimeConfig* c) {
  if (!y.IsMap())
    r.Fail("real_time", "a mapping {method, fallback, beta_max, schedule, bid_weak_steps}", y);
  r.OnlyKeys(y, "real_time", {"method", "fallback", "beta_max", "schedule", "bid_weak_steps"});
  auto one_of = [&](const char* key, std::initializer_list<const char*> allowed, std::string* out) {
    if (!y[key]) return;
    *out = r.String(y[key], std::string("real_time.") + key);
    std::string list;
    for (const char* a : allowed) {
      if (*out == a) return;
      list += (list.empty() ? "" : ", ") + std::string(a);
    }
    r.Fail(std::string("real_time.") + key, list, y[key]);
  };
  one_of("method", {"rtc", "inpaint", "bid"}, &c->method);
  one_of("fallback", {"none", "inpaint"}, &c->fallback);
  one_of("schedule", {"exp", "linear", "hard"}, &c->schedule);
  if (y["beta_max"]) c->beta_max = r.Double(y["beta_max"], "real_time.beta_max");
  if (!(c->beta_max >= 0)) r.Fail("real_time.beta_max", "a non-negative number", y["beta_max"]);
  if (y["bid_weak_steps"])
    c->bid_weak_steps = int(r.Int(y["bid_weak_steps"], "real_time.bid_weak_steps", 0, 100000));
}

std::vector<GateRef> ParseGates(const YamlReader& r, const std::string& model_repository) {
  const YAML::Node& y = r.root();
  std::vector<GateRef> out;
  auto add = [&](const YAML::Node& node, const std::string& key) {
    GateRef g;
    g.name = r.String(node, key);
    fs::path dir(g.name);
    if (dir.is_relative()) dir = fs::path(model_repository) / dir;
    g.config_path = (dir / "gate.yaml").lexically_normal().string();
    if (!Exists(g.config_path))
      throw ConfigError(r.file() + ": key '" + key + "': " + g.config_path + " does not exist");
    g.plugin = PluginOf(g.config_path, "gate");
    out.push_back(g);
  };
  if (y["gate"] && y["gates"])
    throw ConfigError(r.file() + ": keys 'gate' and 'gates': give one of them");
  if (y["gate"]) add(y["gate"], "gate");
  if (const YAML::Node gs = y["gates"]) {
    if (!gs.IsSequence() || gs.size() == 0) r.Fail("gates", "a non-empty list of gate folders", gs);
    for (size_t i = 0; i < gs.size(); ++i) add(gs[i], "gates[" + std::to_string(i) + "]");
  }
  return out;
}

void ParsePolicy(const std::string& path, const std::string& model_repository, PolicyConfig* p) {
  YamlReader r(path);
  const YAML::Node& y = r.root();
  r.OnlyKeys(y, "",
             {"name", "experts", "weights", "profiles", "sampler", "composition", "gate", "gates",
              "n_action_steps", "default_experiment", "description", "real_time"});
  p->file = path;
  p->name = r.String(y["name"], "name");
  std::set<std::string> seen;
  p->experts = ParseExperts(r, model_repository, &seen);
  auto check_names = [&](const WeightMap& w, const std::string& key) {
    for (const auto& [name, value] : w)
      if (!seen.count(name))
        throw ConfigError(path + ": key '" + key + "." + name + "': no expert named '" + name +
                          "' in this policy");
  };
  if (y["weights"]) {
    p->weights = r.Weights(y["weights"], "weights");
    check_names(p->weights, "weights");
  }
  if (y["profiles"]) {
    if (!y["profiles"].IsMap())
      r.Fail("profiles", "a mapping of profile name to weights", y["profiles"]);
    for (const auto& kv : y["profiles"]) {
      const std::string name = r.Key(kv.first, "profiles");
      p->profiles[name] = r.Weights(kv.second, "profiles." + name);
      check_names(p->profiles[name], "profiles." + name);
    }
  }
  if (y["sampler"]) ParseSampler(r, y["sampler"], &p->sampler);
  if (y["composition"]) {
    p->composition = r.String(y["composition"], "composition");
    if (p->composition != "convex" && p->composition != "linear" && p->composition != "l2")
      r.Fail("composition", "convex, linear or l2", y["composition"]);
  }
  p->gates = ParseGates(r, model_repository);
  if (y["n_action_steps"])
    p->n_action_steps = int(r.Int(y["n_action_steps"], "n_action_steps", 1, 100000));
  if (y["default_experiment"])
    p->default_experiment = r.String(y["default_experiment"], "default_experiment");
  if (y["real_time"]) ParseRealTime(r, y["real_time"], &p->real_time);
}

std::vector<std::string> YamlFilesIn(const std::string& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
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
  } catch (const YAML::Exception& e) {  // what the typed readers did not foresee
    return InvalidArgument(path + ": malformed: " + e.what());
  } catch (const fs::filesystem_error& e) {  // a path the OS refused outright
    return InvalidArgument(path + ": " + e.what());
  }
  return Status::Ok();
}

namespace {

void ParseBatching(const YamlReader& r, const YAML::Node& b, BatchingConfig* c) {
  if (!b.IsMap()) r.Fail("batching", "a mapping", b);
  r.OnlyKeys(b, "batching", {"enabled", "max_batch", "max_delay_us"});
  if (b["enabled"]) c->enabled = r.Bool(b["enabled"], "batching.enabled");
  if (b["max_batch"]) c->max_batch = int(r.Int(b["max_batch"], "batching.max_batch", 1, 65536));
  if (b["max_delay_us"])
    c->max_delay_us = int(r.Int(b["max_delay_us"], "batching.max_delay_us", 0, 10000000));
}

void ParseThreads(const YamlReader& r, const YAML::Node& t, ThreadsConfig* c) {
  if (!t.IsMap()) r.Fail("threads", "a mapping", t);
  r.OnlyKeys(t, "threads", {"preprocess", "encode", "engine"});
  if (t["preprocess"]) c->preprocess = int(r.Int(t["preprocess"], "threads.preprocess", 1, 256));
  if (t["encode"]) c->encode = int(r.Int(t["encode"], "threads.encode", 0, 64));
  if (t["engine"]) c->engine = int(r.Int(t["engine"], "threads.engine", 1, 64));
}

void ParseLimits(const YamlReader& r, const YAML::Node& l, LimitsConfig* L) {
  if (!l.IsMap()) r.Fail("limits", "a mapping", l);
  r.OnlyKeys(l, "limits",
             {"max_request_bytes", "max_views", "max_history", "max_inflight", "max_image_side",
              "max_sampler_steps", "max_extra_values", "max_request_pixels", "max_string_bytes",
              "max_queued_bytes", "drain_delay_s", "drain_timeout_s", "max_sessions",
              "session_idle_s", "max_episodes", "episode_idle_s"});
  auto i64 = [&](const char* k, long long lo, long long hi, auto* v) {
    if (l[k]) *v = decltype(+*v)(r.Int(l[k], std::string("limits.") + k, lo, hi));
  };
  auto dbl = [&](const char* k, double* v) {
    if (l[k]) *v = r.Double(l[k], std::string("limits.") + k);
  };
  i64("max_request_bytes", 1024, 1ll << 31, &L->max_request_bytes);
  i64("max_views", 1, 1024, &L->max_views);
  i64("max_history", 1, 1024, &L->max_history);
  i64("max_inflight", 1, 1 << 20, &L->max_inflight);
  i64("max_image_side", 8, 1 << 16, &L->max_image_side);
  i64("max_sampler_steps", 1, 1 << 20, &L->max_sampler_steps);
  i64("max_extra_values", 0, 1 << 28, &L->max_extra_values);
  i64("max_request_pixels", 64, 1ll << 34, &L->max_request_pixels);
  i64("max_string_bytes", 8, 1 << 20, &L->max_string_bytes);
  i64("max_queued_bytes", 1024, 1ll << 40, &L->max_queued_bytes);
  i64("max_sessions", 1, 1 << 24, &L->max_sessions);
  i64("max_episodes", 1, 1 << 28, &L->max_episodes);
  dbl("drain_delay_s", &L->drain_delay_s);
  dbl("drain_timeout_s", &L->drain_timeout_s);
  if (L->drain_delay_s < 0 || L->drain_timeout_s < 0)
    r.Fail("limits.drain_delay_s", "seconds >= 0",
           l["drain_delay_s"] ? l["drain_delay_s"] : l["drain_timeout_s"]);
  dbl("session_idle_s", &L->session_idle_s);
  dbl("episode_idle_s", &L->episode_idle_s);
}

void ParseTls(const YamlReader& r, const YAML::Node& t, TlsConfig* c) {
  if (!t.IsMap()) r.Fail("tls", "a mapping {cert, key, client_ca, require_client_cert}", t);
  r.OnlyKeys(t, "tls", {"cert", "key", "client_ca", "require_client_cert"});
  if (t["cert"]) c->cert = r.Path(t["cert"], "tls.cert");
  if (t["key"]) c->key = r.Path(t["key"], "tls.key");
  if (t["client_ca"]) c->client_ca = r.Path(t["client_ca"], "tls.client_ca");
  if (t["require_client_cert"])
    c->require_client_cert = r.Bool(t["require_client_cert"], "tls.require_client_cert");
  if (c->cert.empty() != c->key.empty()) r.Fail("tls", "both cert and key", t);
  if (c->require_client_cert && c->client_ca.empty())
    r.Fail("tls.client_ca", "a CA file (require_client_cert)", t);
  for (const auto* f : {&c->cert, &c->key, &c->client_ca})
    if (!f->empty() && !Exists(*f))
      throw ConfigError(r.file() + ": key 'tls': " + *f + " does not exist");
}

void ParseAuth(const YamlReader& r, const YAML::Node& a, AuthConfig* c) {
  if (!a.IsMap()) r.Fail("auth", "a mapping {tokens, open_health}", a);
  r.OnlyKeys(a, "auth", {"tokens", "open_health"});
  if (a["tokens"]) c->tokens = r.Path(a["tokens"], "auth.tokens");
  if (a["open_health"]) c->open_health = r.Bool(a["open_health"], "auth.open_health");
  if (!c->tokens.empty() && !Exists(c->tokens))
    throw ConfigError(r.file() + ": key 'auth.tokens': " + c->tokens + " does not exist");
}

void ParseOutcomes(const YamlReader& r, const YAML::Node& o, OutcomesConfig* c) {
  if (!o.IsMap()) r.Fail("outcomes", "a mapping {backend, path, dsn, refresh_s}", o);
  r.OnlyKeys(o, "outcomes", {"backend", "path", "dsn", "refresh_s"});
  if (o["backend"]) c->backend = r.String(o["backend"], "outcomes.backend");
  if (c->backend != "sqlite" && c->backend != "postgres")
    r.Fail("outcomes.backend", "sqlite or postgres", o["backend"]);
  if (o["path"]) c->path = r.Path(o["path"], "outcomes.path");
  if (o["dsn"]) c->dsn = r.String(o["dsn"], "outcomes.dsn");
  if (o["refresh_s"]) c->refresh_s = r.Double(o["refresh_s"], "outcomes.refresh_s");
  if (c->backend == "postgres" && c->dsn.empty())
    r.Fail("outcomes.dsn", "a connection string for postgres", o);
}

// Files named by a key: each entry a file, or a folder of *.yaml files.
std::vector<std::string> FilesOf(const YamlReader& r, const YAML::Node& n, const std::string& key,
                                 bool must_exist) {
  std::vector<std::string> out;
  for (const auto& p : r.Strings(n, key)) {
    const std::string full = r.Resolve(p);
    if (IsDirectory(full)) {
      for (const auto& f : YamlFilesIn(full)) out.push_back(f);
    } else if (Exists(full) || !must_exist) {
      out.push_back(full);
    } else {
      throw ConfigError(r.file() + ": key '" + key + "': " + full + " does not exist");
    }
  }
  return out;
}

void ParseServer(const std::string& path, ServerConfig* c) {
  YamlReader r(path);
  const YAML::Node& y = r.root();
  r.OnlyKeys(y, "",
             {"listen", "metrics_listen", "health_agent_listen", "plugin_dirs", "model_repository",
              "policies", "experiments", "outcomes_db", "outcomes", "batching", "threads", "limits",
              "tls", "auth", "status_pages", "warmup"});
  c->file = path;
  if (y["listen"]) c->listen = r.String(y["listen"], "listen");
  if (y["metrics_listen"]) c->metrics_listen = r.String(y["metrics_listen"], "metrics_listen");
  if (y["health_agent_listen"])
    c->health_agent_listen = r.String(y["health_agent_listen"], "health_agent_listen");
  if (y["status_pages"]) c->status_pages = r.Bool(y["status_pages"], "status_pages");
  if (y["warmup"]) c->warmup = r.Bool(y["warmup"], "warmup");
  if (y["plugin_dirs"])
    for (const auto& d : r.Strings(y["plugin_dirs"], "plugin_dirs"))
      c->plugin_dirs.push_back(r.Resolve(d));
  c->model_repository = y["model_repository"] ? r.Path(y["model_repository"], "model_repository")
                                              : r.Resolve("models");
  if (!IsDirectory(c->model_repository))
    throw ConfigError(path + ": key 'model_repository': " + c->model_repository +
                      " is not a folder");
  if (y["outcomes_db"] && y["outcomes"])
    throw ConfigError(path + ": keys 'outcomes_db' and 'outcomes': give one");
  if (y["outcomes_db"]) c->outcomes.path = r.Path(y["outcomes_db"], "outcomes_db");
  if (y["outcomes"]) ParseOutcomes(r, y["outcomes"], &c->outcomes);
  c->outcomes_db = c->outcomes.path;
  if (y["batching"]) ParseBatching(r, y["batching"], &c->batching);
  if (y["threads"]) ParseThreads(r, y["threads"], &c->threads);
  if (y["limits"]) ParseLimits(r, y["limits"], &c->limits);
  if (y["tls"]) ParseTls(r, y["tls"], &c->tls);
  if (y["auth"]) ParseAuth(r, y["auth"], &c->auth);
  std::set<std::string> names;
  if (y["policies"])
    for (const auto& f : FilesOf(r, y["policies"], "policies", true)) {
      PolicyConfig pc;
      ParsePolicy(f, c->model_repository, &pc);
      if (!names.insert(pc.name).second)
        throw ConfigError(f + ": key 'name': policy '" + pc.name + "' is defined twice");
      c->policies.push_back(std::move(pc));
    }
  if (y["experiments"]) c->experiment_files = FilesOf(r, y["experiments"], "experiments", false);
}

}  // namespace

Status LoadServerConfig(const std::string& path, ServerConfig* out) {
  try {
    ServerConfig c;
    ParseServer(path, &c);
    *out = std::move(c);
  } catch (const ConfigError& e) {
    return InvalidArgument(e.message);
  } catch (const YAML::Exception& e) {  // what the typed readers did not foresee
    return InvalidArgument(path + ": malformed: " + e.what());
  } catch (const fs::filesystem_error& e) {  // a path the OS refused outright
    return InvalidArgument(path + ": " + e.what());
  }
  return Status::Ok();
}

}  // namespace omnid
