// A one-line text progress bar on stderr, safe to update from several threads.
#pragma once

#include <chrono>
#include <mutex>
#include <string>

namespace omnid::sim {

class ProgressBar {
 public:
  ProgressBar(std::string label, int total, bool enabled = true);
  /// Records one finished item; `note` is shown after the counts (e.g. "ok 12").
  void Tick(const std::string& note = "");
  void Finish();

 private:
  void Draw(const std::string& note);
  std::string label_;
  int total_, done_ = 0;
  bool enabled_, finished_ = false;
  std::mutex mutex_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace omnid::sim
