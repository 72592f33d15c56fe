// TokenAuth: bearer tokens with scopes, checked per call. Clients send `authorization: Bearer
// <secret>`; the tokens file holds only each secret's SHA-256, the scopes it grants (predict,
// report, admin) and optionally the robot_id prefix it may act for:
//
//   tokens:
//     - {name: lab-a, sha256: 9f86d0..., scopes: [predict, report], robot_prefix: "lab-a-"}
//     - {name: ops, sha256: 2c26b4..., scopes: [admin, predict, report]}
//
// A missing or unknown token is UNAUTHENTICATED; a known token without the call's scope, or a
// robot_id outside its prefix, is PERMISSION_DENIED. The file is reread when it changes (checked
// at most once a second); a file that no longer parses keeps the previous table and says why on
// stderr. grpc.health.v1 and reflection stay open; /metrics is a separate port.
#pragma once

#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "common/status.h"

namespace omnid {

enum class Scope { kPredict, kReport, kAdmin };
const char* ScopeName(Scope s);

struct TokenEntry {
  std::string name, sha256;  // lowercase hex
  std::vector<Scope> scopes;
  std::string robot_prefix;  // "" = any robot
};

// Lowercase hex SHA-256 of `text`.
std::string Sha256Hex(const std::string& text);

// Parses a tokens file; errors name the file and the key.
Status LoadTokens(const std::string& path, std::vector<TokenEntry>* out);

class TokenAuth {
 public:
  // An empty path: every call passes.
  static Status Create(const std::string& path, std::unique_ptr<TokenAuth>* out);

  // `authorization` is the call's metadata value ("" when absent); `robot_id` the robot the call
  // acts for ("" when it names none, which a token with a robot prefix may not do), or nullopt for
  // calls that act for no robot (listing, describing, reading an experiment, reloading): a robot
  // prefix does not restrict those.
  Status Check(const std::string& authorization, Scope scope,
               const std::optional<std::string>& robot_id);
  // The robot prefix of the token in `authorization` ("" for any robot or an unknown token): what
  // the status pages may show it.
  std::string RobotPrefix(const std::string& authorization);

 private:
  void ReloadIfChanged();
  std::string path_;
  std::mutex mu_;
  std::map<std::string, TokenEntry> by_hash_;
  std::chrono::steady_clock::time_point next_check_;
  int64_t mtime_ = 0;
};

}  // namespace omnid
