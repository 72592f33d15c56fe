#include "service/auth.h"

#include <openssl/evp.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <filesystem>
#include <iostream>

#include "config/yaml_reader.h"

namespace omnid {
namespace {

int64_t MtimeOf(const std::string& path) {
  std::error_code ec;
  const auto t = std::filesystem::last_write_time(path, ec);
  return ec ? -1 : int64_t(t.time_since_epoch().count());
}

Scope ParseScope(const YamlReader& r, const YAML::Node& n, const std::string& key) {
  const std::string s = r.String(n, key);
  if (s == "predict") return Scope::kPredict;
  if (s == "report") return Scope::kReport;
  if (s == "admin") return Scope::kAdmin;
  r.Fail(key, "predict, report or admin", n);
}

}  // namespace

const char* ScopeName(Scope s) {
  switch (s) {
    case Scope::kPredict: return "predict";
    case Scope::kReport: return "report";
    case Scope::kAdmin: return "admin";
  }
  return "?";
}

std::string Sha256Hex(const std::string& text) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  EVP_Digest(text.data(), text.size(), digest, &n, EVP_sha256(), nullptr);
  static const char* kHex = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < n; ++i) {
    out += kHex[digest[i] >> 4];
    out += kHex[digest[i] & 15];
  }
  return out;
}

Status LoadTokens(const std::string& path, std::vector<TokenEntry>* out) {
  try {
    YamlReader r(path);
    r.OnlyKeys(r.root(), "", {"tokens"});
    const YAML::Node list = r.root()["tokens"];
    if (!list || !list.IsSequence())
      r.Fail("tokens", "a list of {name, sha256, scopes, robot_prefix}", list);
    for (size_t i = 0; i < list.size(); ++i) {
      const std::string key = "tokens[" + std::to_string(i) + "]";
      const YAML::Node& t = list[i];
      if (!t.IsMap()) r.Fail(key, "a mapping", t);
      r.OnlyKeys(t, key, {"name", "sha256", "scopes", "robot_prefix"});
      TokenEntry e;
      e.name = r.String(t["name"], key + ".name");
      e.sha256 = r.String(t["sha256"], key + ".sha256");
      std::transform(e.sha256.begin(), e.sha256.end(), e.sha256.begin(), ::tolower);
      if (e.sha256.size() != 64 ||
          e.sha256.find_first_not_of("0123456789abcdef") != std::string::npos)
        r.Fail(key + ".sha256", "64 hex digits (the SHA-256 of the secret)", t["sha256"]);
      if (!t["scopes"] || !t["scopes"].IsSequence())
        r.Fail(key + ".scopes", "a list of scopes", t["scopes"]);
      for (size_t k = 0; k < t["scopes"].size(); ++k)
        e.scopes.push_back(
            ParseScope(r, t["scopes"][k], key + ".scopes[" + std::to_string(k) + "]"));
      if (t["robot_prefix"]) e.robot_prefix = r.String(t["robot_prefix"], key + ".robot_prefix");
      out->push_back(std::move(e));
    }
  } catch (const ConfigError& e) {
    return InvalidArgument(e.message);
  } catch (const YAML::Exception& e) {  // what the typed readers did not foresee
    return InvalidArgument(path + ": malformed: " + e.what());
  }
  return Status::Ok();
}

Status TokenAuth::Create(const std::string& path, std::unique_ptr<TokenAuth>* out) {
  auto a = std::unique_ptr<TokenAuth>(new TokenAuth());
  a->path_ = path;
  if (!path.empty()) {
    std::vector<TokenEntry> entries;
    if (Status s = LoadTokens(path, &entries); !s.ok()) return s;
    for (auto& e : entries) a->by_hash_[e.sha256] = std::move(e);
    a->mtime_ = MtimeOf(path);
  }
  *out = std::move(a);
  return Status::Ok();
}

void TokenAuth::ReloadIfChanged() {
  const auto now = std::chrono::steady_clock::now();
  if (now < next_check_) return;
  next_check_ = now + std::chrono::seconds(1);
  const int64_t m = MtimeOf(path_);
  if (m == mtime_) return;
  mtime_ = m;
  std::vector<TokenEntry> entries;
  if (Status s = LoadTokens(path_, &entries); !s.ok()) {
    std::cerr << "omnid-server: tokens not reloaded, the previous ones stay: " << s.message()
              << std::endl;
    return;
  }
  by_hash_.clear();
  for (auto& e : entries) by_hash_[e.sha256] = std::move(e);
  std::cerr << "omnid-server: reloaded " << by_hash_.size() << " tokens from " << path_
            << std::endl;
}

Status TokenAuth::Check(const std::string& authorization, Scope scope,
                        const std::optional<std::string>& robot_id) {
  if (path_.empty()) return Status::Ok();
  static const std::string kBearer = "Bearer ";
  if (authorization.rfind(kBearer, 0) != 0 || authorization.size() == kBearer.size())
    return Status(StatusCode::kUnauthenticated,
                  "authorization: a 'Bearer <token>' metadata entry is required");
  const std::string hash = Sha256Hex(authorization.substr(kBearer.size()));
  std::lock_guard<std::mutex> lock(mu_);
  ReloadIfChanged();
  auto it = by_hash_.find(hash);
  if (it == by_hash_.end())
    return Status(StatusCode::kUnauthenticated, "authorization: unknown token");
  const TokenEntry& e = it->second;
  if (std::find(e.scopes.begin(), e.scopes.end(), scope) == e.scopes.end() &&
      std::find(e.scopes.begin(), e.scopes.end(), Scope::kAdmin) == e.scopes.end())
    return Status(StatusCode::kPermissionDenied,
                  "token '" + e.name + "' lacks the '" + ScopeName(scope) + "' scope");
  if (robot_id && !e.robot_prefix.empty() && robot_id->rfind(e.robot_prefix, 0) != 0)
    return Status(StatusCode::kPermissionDenied,
                  "token '" + e.name + "' may act only for robots '" + e.robot_prefix +
                      "*', not '" + *robot_id + "'" +
                      (robot_id->empty() ? " (the call names no robot_id)" : ""));
  return Status::Ok();
}

std::string TokenAuth::RobotPrefix(const std::string& authorization) {
  static const std::string kBearer = "Bearer ";
  if (path_.empty() || authorization.rfind(kBearer, 0) != 0) return "";
  const std::string hash = Sha256Hex(authorization.substr(kBearer.size()));
  std::lock_guard<std::mutex> lock(mu_);
  auto it = by_hash_.find(hash);
  return it == by_hash_.end() ? "" : it->second.robot_prefix;
}

}  // namespace omnid
