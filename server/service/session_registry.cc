#include "service/session_registry.h"

#include <algorithm>
#include <vector>

namespace omnid {

SessionRegistry::SessionRegistry(size_t max_sessions, double idle_s, Metrics* metrics)
    : max_(max_sessions < 1 ? 1 : max_sessions),
      idle_(std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          std::chrono::duration<double>(idle_s))),
      metrics_(metrics),
      reaper_([this] { Reap(); }) {}

SessionRegistry::~SessionRegistry() {
  {
    std::lock_guard<std::recursive_mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  reaper_.join();
}

bool SessionRegistry::Admit(const void* key, Handle h) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  while (sessions_.size() >= max_) {
    // The least recently used session that is idle makes room.
    std::vector<std::pair<std::chrono::steady_clock::time_point, const void*>> order;
    for (auto& [k, s] : sessions_) order.emplace_back(s.used, k);
    std::sort(order.begin(), order.end());
    bool made_room = false;
    for (const auto& [used, k] : order) {
      Handle victim = sessions_[k];
      if (!victim.end_if_idle(
              "evicted: the server holds limits.max_sessions sessions; reopen the session"))
        continue;
      sessions_.erase(k);
      if (metrics_) metrics_->Evicted("stream_session", "lru");
      made_room = true;
      break;
    }
    if (!made_room) return false;
  }
  h.used = std::chrono::steady_clock::now();
  sessions_[key] = std::move(h);
  return true;
}

void SessionRegistry::Touch(const void* key) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  auto it = sessions_.find(key);
  if (it != sessions_.end()) it->second.used = std::chrono::steady_clock::now();
}

void SessionRegistry::Remove(const void* key) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  sessions_.erase(key);
}

size_t SessionRegistry::size() const {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  return sessions_.size();
}

void SessionRegistry::Reap() {
  std::unique_lock<std::recursive_mutex> lock(mu_);
  while (!stop_) {
    cv_.wait_for(lock, std::chrono::milliseconds(500));
    const auto now = std::chrono::steady_clock::now();
    std::vector<const void*> stale;
    for (auto& [k, s] : sessions_)
      if (now - s.used > idle_) stale.push_back(k);
    for (const void* k : stale) {
      auto it = sessions_.find(k);
      if (it == sessions_.end()) continue;
      Handle h = it->second;
      if (!h.end_if_idle("evicted: idle longer than limits.session_idle_s; reopen the session"))
        continue;
      sessions_.erase(k);
      if (metrics_) metrics_->Evicted("stream_session", "ttl");
    }
  }
}

}  // namespace omnid
