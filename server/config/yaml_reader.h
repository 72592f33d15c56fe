// YamlReader: typed values out of one YAML file, on the SDK's reader (plugins/sdk/
// omnid_expert_yaml.hpp, which the plugins read their expert.yaml with). Every failure throws
// ConfigError naming the file, the key and what was expected; an unknown key names the nearest
// known one; relative paths resolve against the file's folder.
#pragma once

#include <yaml-cpp/yaml.h>

#include <filesystem>
#include <set>
#include <string>
#include <vector>

#include "common/status.h"
#include "config/server_config.h"
#include "omnid_expert_yaml.hpp"

namespace omnid {

// Reads typed values out of one YAML file; every failure throws ConfigError naming file and key.
class YamlReader final : public sdk::BasicYamlReader<ConfigError> {
 public:
  explicit YamlReader(std::string file) : BasicYamlReader(std::move(file)) { root_ = load(); }

  const YAML::Node& root() const { return root_; }
  std::string dir() const { return std::filesystem::path(file()).parent_path().string(); }

  [[noreturn]] void Fail(const std::string& key, const std::string& expected,
                         const YAML::Node& got) const {
    std::string shown = "nothing";
    if (got && got.IsScalar())
      shown = "'" + got.Scalar() + "'";
    else if (got && got.IsSequence())
      shown = "a list";
    else if (got && got.IsMap())
      shown = "a mapping";
    throw ConfigError(file() + ": key '" + key + "': expected " + expected + ", got " + shown);
  }

  // A mapping's key as a string; a key that is a list or a mapping is refused.
  std::string Key(const YAML::Node& k, const std::string& where) const {
    if (!k || !k.IsScalar()) Fail(where.empty() ? "(top level)" : where, "string keys", k);
    return k.Scalar();
  }

  void OnlyKeys(const YAML::Node& map, const std::string& where,
                const std::set<std::string>& allowed) const {
    for (const auto& kv : map) {
      const std::string k = Key(kv.first, where);
      if (!allowed.count(k)) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
        const std::string near =
            sdk::nearest_key(k, std::vector<std::string>(allowed.begin(), allowed.end()));
        throw ConfigError(file() + ": unknown key '" + (where.empty() ? k : where + "." + k) + "'" +
                          (near.empty() ? "" : " (did you mean '" + near + "'?)") +
                          " (expected one of: " + list + ")");
      }
    }
  }

  std::string String(const YAML::Node& n, const std::string& key) const {
    if (!n || !n.IsScalar()) Fail(key, "a string", n);
    return n.Scalar();
  }
  long long Int(const YAML::Node& n, const std::string& key, long long lo, long long hi) const {
    long long v = 0;
    try {
      if (!n || !n.IsScalar()) throw YAML::Exception(YAML::Mark(), "");
      v = n.as<long long>();
    } catch (const YAML::Exception&) {
      Fail(key, "an integer", n);
    }
    if (v < lo || v > hi)
      Fail(key, "an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]", n);
    return v;
  }
  double Double(const YAML::Node& n, const std::string& key) const {
    try {
      if (n && n.IsScalar()) return n.as<double>();
    } catch (const YAML::Exception&) {
    }
    Fail(key, "a number", n);
  }
  bool Bool(const YAML::Node& n, const std::string& key) const {
    try {
      if (n && n.IsScalar()) return n.as<bool>();
    } catch (const YAML::Exception&) {
    }
    Fail(key, "true or false", n);
  }
  std::vector<std::string> Strings(const YAML::Node& n, const std::string& key) const {
    if (n && n.IsScalar()) return {n.Scalar()};
    if (!n || !n.IsSequence()) Fail(key, "a list of strings", n);
    std::vector<std::string> out;
    for (size_t i = 0; i < n.size(); ++i)
      out.push_back(String(n[i], key + "[" + std::to_string(i) + "]"));
    return out;
  }
  WeightMap Weights(const YAML::Node& n, const std::string& key) const {
    if (!n || !n.IsMap()) Fail(key, "a mapping of expert name to weight", n);
    WeightMap out;
    for (const auto& kv : n) {
      const std::string name = Key(kv.first, key);
      out[name] = float(Double(kv.second, key + "." + name));
    }
    return out;
  }
  // A path relative to this file's folder.
  std::string Path(const YAML::Node& n, const std::string& key) const {
    const std::string p = String(n, key);
    return Resolve(p);
  }
  std::string Resolve(const std::string& p) const {
    std::filesystem::path path(p);
    if (path.is_relative()) path = std::filesystem::path(dir()) / path;
    return path.lexically_normal().string();
  }

 private:
  YAML::Node root_;
};

}  // namespace omnid
