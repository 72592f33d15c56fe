// SessionFrames: one StreamPredict session's prepared frames (engine/observation.h's
// PreparedFrame) and, beside each, the per-frame features of the experts that encode per frame
// (omnid_expert_info.frame_dim). With n_obs_steps 2 every call of a session repeats the frame its
// predecessor sent, so a call decodes, resizes and unprojects only its newest frame, and such
// experts encode each frame once. Bounded: only the frames of the latest call's history are kept.
// Thread-safe; a session has one call in flight at a time, so a frame is never prepared twice at
// once.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>

#include "engine/observation.h"

namespace omnid {

class SessionFrames {
 public:
  // The frame with this id, or null.
  std::shared_ptr<PreparedFrame> Find(uint64_t frame) const {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = frames_.find(frame);
    return it == frames_.end() ? nullptr : it->second.frame;
  }
  void Insert(uint64_t frame, std::shared_ptr<PreparedFrame> f) {
    std::lock_guard<std::mutex> lock(mu_);
    frames_[frame].frame = std::move(f);
  }
  // Keeps only these frames (the history of the call just planned).
  void Retain(const std::vector<uint64_t>& keep) {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = frames_.begin(); it != frames_.end();) {
      bool kept = false;
      for (uint64_t k : keep) kept = kept || k == it->first;
      it = kept ? std::next(it) : frames_.erase(it);
    }
  }
  // An expert's features of a frame; `owner` identifies the expert instance within its generation
  // (the two together are unique).
  bool GetFeatures(uint64_t generation, const void* owner, uint64_t frame,
                   std::vector<float>* out) const {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = frames_.find(frame);
    if (it == frames_.end()) return false;
    auto f = it->second.features.find({generation, owner});
    if (f == it->second.features.end()) return false;
    *out = f->second;
    return true;
  }
  void PutFeatures(uint64_t generation, const void* owner, uint64_t frame,
                   std::vector<float> features) {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = frames_.find(frame);
    if (it == frames_.end()) return;  // the frame left the history meanwhile
    it->second.features[{generation, owner}] = std::move(features);
  }
  size_t size() const {
    std::lock_guard<std::mutex> lock(mu_);
    return frames_.size();
  }

 private:
  struct Entry {
    std::shared_ptr<PreparedFrame> frame;
    std::map<std::pair<uint64_t, const void*>, std::vector<float>> features;
  };
  mutable std::mutex mu_;
  std::map<uint64_t, Entry> frames_;
};

}  // namespace omnid
