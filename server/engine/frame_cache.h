// FrameCache: one StreamPredict session's per-frame expert features. With n_obs_steps 2 every
// request of a session repeats the frame its predecessor sent; experts that encode per frame
// (omnid_expert_info.frame_dim) then encode each frame once and combine the cached features.
// Bounded: it keeps the newest `frames_per_expert` frames of each expert.
#pragma once

#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <tuple>
#include <vector>

namespace omnid {

class FrameCache {
 public:
  explicit FrameCache(size_t frames_per_expert)
      : capacity_(frames_per_expert < 1 ? 1 : frames_per_expert) {}

  // `owner` identifies the expert instance within its generation (the two together are unique).
  bool Get(uint64_t generation, const void* owner, uint64_t frame, std::vector<float>* out) const {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = entries_.find({generation, owner, frame});
    if (it == entries_.end()) return false;
    *out = it->second;
    return true;
  }

  void Put(uint64_t generation, const void* owner, uint64_t frame, std::vector<float> features) {
    std::lock_guard<std::mutex> lock(mu_);
    const Key key{generation, owner, frame};
    if (!entries_.emplace(key, std::move(features)).second) return;
    auto& order = order_[{generation, owner}];
    order.push_back(frame);
    while (order.size() > capacity_) {
      entries_.erase({generation, owner, order.front()});
      order.pop_front();
    }
  }

  size_t size() const {
    std::lock_guard<std::mutex> lock(mu_);
    return entries_.size();
  }

 private:
  using Key = std::tuple<uint64_t, const void*, uint64_t>;
  const size_t capacity_;
  mutable std::mutex mu_;
  std::map<Key, std::vector<float>> entries_;
  std::map<std::pair<uint64_t, const void*>, std::deque<uint64_t>> order_;
};

}  // namespace omnid
