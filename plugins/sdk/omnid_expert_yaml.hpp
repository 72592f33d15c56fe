// Header-only helpers for plugins that read an expert.yaml with yaml-cpp: typed keys whose errors
// name the file and the key, and the keys every expert shares whatever runs it (docs/training.md,
// "The expert folder"): the DDPM schedule, the family and its noise levels, min/max statistics and
// the declared inputs. dp_native and torchscript both read them here, so one expert.yaml key means
// the same thing to every plugin. The server's config reader (server/config/yaml_reader.h) is
// built on this one: every YAML file omnid reads names its file and key the same way, and a key
// nobody declared is refused with the nearest declared one.
#pragma once

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <initializer_list>
#include <stdexcept>
#include <string>
#include <vector>

#include "omnid_plugin.h"
#include "omnid_plugin.hpp"
#include "omnid_schedule.hpp"
#include "omnid_text.hpp"

namespace omnid::sdk {

struct MinMax {
  std::vector<float> min, max;
};

// The nearest of `known` to `key` when it is a near miss (at most a third of its letters, and
// at most 3, differ), else "".
inline std::string nearest_key(const std::string& key, const std::vector<std::string>& known) {
  std::string best;
  size_t best_d = std::min<size_t>(3, std::max<size_t>(1, key.size() / 3)) + 1;
  for (const std::string& k : known) {
    const size_t d = edit_distance(key, k);
    if (d < best_d) best_d = d, best = k;
  }
  return best;
}

// Reads typed values out of one YAML file; errors throw Error naming the file and the key. The
// plugins' reader (YamlReader below) throws InvalidArgument, so a plugin's create fails with
// OMNID_ERR_INVALID_ARGUMENT; the server's throws its ConfigError.
template <class Error>
class BasicYamlReader {
 public:
  explicit BasicYamlReader(std::string file) : file_(std::move(file)) {}

  const std::string& file() const { return file_; }

  // Loads the file as a mapping; throws naming the file.
  YAML::Node load() const {
    YAML::Node y;
    try {
      y = YAML::LoadFile(file_);
    } catch (const YAML::BadFile&) {
      raise(file_ + ": cannot read file");
    } catch (const YAML::Exception& e) {
      raise(file_ + ": not valid YAML: " + e.what());
    }
    if (!y.IsMap()) raise(file_ + ": expected a mapping at the top level");
    return y;
  }

  [[noreturn]] void fail(const std::string& key, const std::string& what) const {
    raise(file_ + ": key '" + key + "': " + what);
  }

  // Declares the keys mapping `node` (at `path`, "" for the top level) may hold: any other is an
  // error naming the file, the key and the nearest declared key. Keys that only document (written
  // by the trainer, read by no plugin) are declared too, so a typo never passes silently.
  void allow(const YAML::Node& node, const std::string& path,
             std::initializer_list<const char*> keys) const {
    if (!node || !node.IsMap()) return;
    const std::vector<std::string> known(keys.begin(), keys.end());
    for (const auto& kv : node) {
      if (!kv.first.IsScalar()) fail(path.empty() ? "(top level)" : path, "keys must be strings");
      const std::string k = kv.first.Scalar();
      if (std::find(known.begin(), known.end(), k) != known.end()) continue;
      const std::string full = path.empty() ? k : path + "." + k;
      const std::string near = nearest_key(k, known);
      std::string list;
      for (const auto& a : known) list += (list.empty() ? "" : ", ") + a;
      raise(file_ + ": unknown key '" + full + "'" +
            (near.empty() ? "" : " (did you mean '" + near + "'?)") + "; known: " + list);
    }
  }

  template <typename T>
  void opt(const YAML::Node& node, const std::string& key, const std::string& path, T* out) const {
    if (!node || !node.IsMap() || !node[key]) return;
    try {
      *out = node[key].as<T>();
    } catch (const YAML::Exception&) {
      fail(path.empty() ? key : path + "." + key, "has the wrong type");
    }
  }

  template <typename T>
  T req(const YAML::Node& node, const std::string& key) const {
    if (!node[key]) raise(file_ + ": missing key '" + key + "'");
    T v{};
    opt(node, key, "", &v);
    return v;
  }

  MinMax minmax(const YAML::Node& node, const std::string& path, size_t n) const {
    MinMax m;
    if (!node || !node["min"] || !node["max"]) fail(path, "needs min and max");
    opt(node, "min", path, &m.min);
    opt(node, "max", path, &m.max);
    if (m.min.size() != n || m.max.size() != n)
      fail(path, "needs " + std::to_string(n) + " values in min and max, got " +
                     std::to_string(m.min.size()) + " and " + std::to_string(m.max.size()));
    return m;
  }

  void positive(const std::string& key, int v) const {
    if (v <= 0) fail(key, "must be positive, got " + std::to_string(v));
  }

  void positive(const std::string& key, const std::vector<int>& v) const {
    if (v.empty()) fail(key, "must not be empty");
    for (int x : v) positive(key, x);
  }

 protected:
  [[noreturn]] void raise(const std::string& message) const { throw Error(message); }

 private:
  std::string file_;
};

using YamlReader = BasicYamlReader<InvalidArgument>;

// `schedule:` (num_train_timesteps, beta_schedule, beta_start, beta_end, prediction_type,
// clip_sample, clip_sample_range, variance_type); missing keys take Diffusion Policy's defaults.
inline omnid_schedule read_schedule(const YamlReader& r, const YAML::Node& s) {
  r.allow(s, "schedule",
          {"num_train_timesteps", "beta_schedule", "beta_start", "beta_end", "prediction_type",
           "clip_sample", "clip_sample_range", "variance_type"});
  omnid_schedule sc{};
  sc.num_train_timesteps = 100;
  std::string beta = "squaredcos_cap_v2", pred = "epsilon", variance = "fixed_small";
  sc.beta_start = 1e-4f;
  sc.beta_end = 2e-2f;
  bool clip = true;
  sc.clip_sample_range = 1.0f;
  r.opt(s, "num_train_timesteps", "schedule", &sc.num_train_timesteps);
  r.opt(s, "beta_schedule", "schedule", &beta);
  r.opt(s, "beta_start", "schedule", &sc.beta_start);
  r.opt(s, "beta_end", "schedule", &sc.beta_end);
  r.opt(s, "prediction_type", "schedule", &pred);
  r.opt(s, "clip_sample", "schedule", &clip);
  r.opt(s, "clip_sample_range", "schedule", &sc.clip_sample_range);
  r.opt(s, "variance_type", "schedule", &variance);
  r.positive("schedule.num_train_timesteps", sc.num_train_timesteps);
  sc.beta_schedule = parse_beta_schedule(beta);
  if (sc.beta_schedule == 0) r.fail("schedule.beta_schedule", "unknown '" + beta + "'");
  sc.prediction_type = parse_prediction_type(pred);
  if (sc.prediction_type < OMNID_PREDICT_EPSILON || sc.prediction_type > OMNID_PREDICT_V)
    r.fail("schedule.prediction_type", "'" + pred + "' is not epsilon, sample or v_prediction");
  if (variance != "fixed_small")
    r.fail("schedule.variance_type", "'" + variance + "': the server samples with fixed_small");
  sc.clip_sample = clip ? 1 : 0;
  return sc;
}

// `family:` (ddpm | edm | consistency | flow) and the noise levels in `family_params:`.
inline void read_family(const YamlReader& r, const YAML::Node& y, omnid_family* family,
                        omnid_noise_levels* noise) {
  std::string name = "ddpm";
  r.opt(y, "family", "", &name);
  if (name == "ddpm")
    *family = OMNID_FAMILY_DDPM;
  else if (name == "edm")
    *family = OMNID_FAMILY_EDM;
  else if (name == "consistency")
    *family = OMNID_FAMILY_CONSISTENCY;
  else if (name == "flow")
    *family = OMNID_FAMILY_FLOW;
  else
    r.fail("family", "'" + name + "' is not ddpm, edm, consistency or flow");
  *noise = {0.02f, 80.0f, 0.5f, 7.0f};
  const YAML::Node f = y["family_params"];
  // p_mean and p_std are the trainer's noise-level distribution; noise_scale, noise_offset and
  // time_scale the c_noise map (read by the plugins that need them).
  r.allow(f, "family_params",
          {"sigma_min", "sigma_max", "sigma_data", "rho", "noise_scale", "noise_offset", "p_mean",
           "p_std", "time_scale"});
  r.opt(f, "sigma_min", "family_params", &noise->sigma_min);
  r.opt(f, "sigma_max", "family_params", &noise->sigma_max);
  r.opt(f, "sigma_data", "family_params", &noise->sigma_data);
  r.opt(f, "rho", "family_params", &noise->rho);
  if (*family == OMNID_FAMILY_EDM || *family == OMNID_FAMILY_CONSISTENCY) {
    if (!(noise->sigma_min > 0 && noise->sigma_max > noise->sigma_min))
      r.fail("family_params", "needs 0 < sigma_min < sigma_max");
    if (!(noise->sigma_data > 0)) r.fail("family_params.sigma_data", "must be positive");
  }
}

// One entry of `inputs:` as the plugin declares it: spec's strings are held in `name` / `camera`
// and pointed at by specs_of() once the decls sit where they will live.
struct InputDecl {
  omnid_input_spec spec{};
  std::string name, camera;
};

inline int32_t parse_input_kind(const std::string& kind) {
  if (kind == "rgb") return OMNID_INPUT_RGB;
  if (kind == "depth") return OMNID_INPUT_DEPTH;
  if (kind == "pointcloud") return OMNID_INPUT_POINTCLOUD;
  if (kind == "proprio") return OMNID_INPUT_PROPRIO;
  if (kind == "camera") return OMNID_INPUT_CAMERA;
  if (kind == "extra") return OMNID_INPUT_EXTRA;
  if (kind == "mask") return OMNID_INPUT_MASK;
  return 0;
}

// `inputs:`: a list of {kind, name, camera, height, width, length, num_points, bounds_min,
// bounds_max}, checked for what each kind needs.
inline std::vector<InputDecl> read_inputs(const YamlReader& r, const YAML::Node& list) {
  if (!list || !list.IsSequence() || list.size() == 0)
    r.fail("inputs", "needs a list of at least one input");
  std::vector<InputDecl> out;
  for (size_t i = 0; i < list.size(); ++i) {
    const YAML::Node n = list[i];
    const std::string at = "inputs[" + std::to_string(i) + "]";
    r.allow(n, at,
            {"kind", "name", "camera", "height", "width", "length", "num_points", "bounds_min",
             "bounds_max"});
    InputDecl d;
    std::string kind;
    r.opt(n, "kind", at, &kind);
    r.opt(n, "name", at, &d.name);
    r.opt(n, "camera", at, &d.camera);
    d.spec.kind = parse_input_kind(kind);
    if (d.spec.kind == 0)
      r.fail(at + ".kind",
             "'" + kind + "' is not rgb, depth, mask, pointcloud, proprio, camera or extra");
    if (d.name.empty()) r.fail(at + ".name", "missing");
    for (const auto& o : out)
      if (o.name == d.name) r.fail(at + ".name", "'" + d.name + "' is declared twice");
    r.opt(n, "height", at, &d.spec.height);
    r.opt(n, "width", at, &d.spec.width);
    r.opt(n, "length", at, &d.spec.length);
    r.opt(n, "num_points", at, &d.spec.num_points);
    std::vector<float> lo, hi;
    r.opt(n, "bounds_min", at, &lo);
    r.opt(n, "bounds_max", at, &hi);
    const int32_t k = d.spec.kind;
    const bool image = k == OMNID_INPUT_RGB || k == OMNID_INPUT_DEPTH || k == OMNID_INPUT_MASK ||
                       k == OMNID_INPUT_CAMERA;
    if (image || k == OMNID_INPUT_POINTCLOUD) {
      if (d.camera.empty()) r.fail(at + ".camera", "a " + kind + " input names its camera");
    }
    if (image) {
      r.positive(at + ".height", d.spec.height);
      r.positive(at + ".width", d.spec.width);
    }
    if (k == OMNID_INPUT_PROPRIO || k == OMNID_INPUT_EXTRA)
      r.positive(at + ".length", d.spec.length);
    if (k == OMNID_INPUT_POINTCLOUD) {
      r.positive(at + ".num_points", d.spec.num_points);
      if (lo.size() != 3 || hi.size() != 3) r.fail(at + ".bounds_min", "needs 3 values each");
      for (size_t j = 0; j < 3; ++j) {
        d.spec.bounds_min[j] = lo[j];
        d.spec.bounds_max[j] = hi[j];
      }
    }
    out.push_back(std::move(d));
  }
  return out;
}

// The specs to describe, pointing into `decls` (valid while `decls` is neither moved nor changed).
inline std::vector<omnid_input_spec> specs_of(const std::vector<InputDecl>& decls) {
  std::vector<omnid_input_spec> specs;
  for (const auto& d : decls) {
    omnid_input_spec s = d.spec;
    s.name = d.name.c_str();
    s.camera = d.camera.c_str();
    specs.push_back(s);
  }
  return specs;
}

}  // namespace omnid::sdk
