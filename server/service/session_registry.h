// SessionRegistry: bounds the StreamPredict sessions a server holds (each keeps a robot's history
// and per-frame features). Past limits.max_sessions a new session evicts the least recently used
// idle one (none idle: the new one is refused with RESOURCE_EXHAUSTED); a session idle past
// limits.session_idle_s is ended. An evicted session ends with UNAVAILABLE ("evicted"), which the
// clients answer by reopening it and re-sending the history. Evictions are counted in
// omnid_state_evictions_total{what="stream_session"}.
#pragma once

#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <mutex>
#include <thread>

#include "metrics/metrics.h"

namespace omnid {

class SessionRegistry {
 public:
  // A session's side: end it if it is idle (no request in flight), returning whether it ended.
  // Called with the registry's lock held, possibly from the reaper thread.
  struct Handle {
    std::function<bool(const char* why)> end_if_idle;
    std::chrono::steady_clock::time_point used;
  };

  SessionRegistry(size_t max_sessions, double idle_s, Metrics* metrics);
  ~SessionRegistry();

  // Registers a new session; false when the registry is full of busy sessions.
  bool Admit(const void* key, Handle h);
  void Touch(const void* key);
  void Remove(const void* key);
  size_t size() const;

 private:
  void Reap();
  const size_t max_;
  const std::chrono::steady_clock::duration idle_;
  Metrics* metrics_;
  mutable std::recursive_mutex mu_;  // a session may end (and Remove itself) inside end()
  std::map<const void*, Handle> sessions_;
  std::condition_variable_any cv_;
  bool stop_ = false;
  std::thread reaper_;
};

}  // namespace omnid
