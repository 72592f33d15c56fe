#include "omnid/sim/progress.h"

#include <cstdio>

namespace omnid::sim {

ProgressBar::ProgressBar(std::string label, int total, bool enabled)
    : label_(std::move(label)),
      total_(total),
      enabled_(enabled),
      start_(std::chrono::steady_clock::now()) {
  if (enabled_) Draw("");
}

void ProgressBar::Tick(const std::string& note) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++done_;
  if (enabled_) Draw(note);
}

void ProgressBar::Draw(const std::string& note) {
  constexpr int kWidth = 30;
  const int filled = total_ > 0 ? std::min(kWidth, done_ * kWidth / total_) : 0;
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  std::string bar(filled, '#');
  bar.resize(kWidth, '.');
  std::fprintf(stderr, "\r%s [%s] %d/%d %.0fs %s   ", label_.c_str(), bar.c_str(), done_, total_,
               secs, note.c_str());
  std::fflush(stderr);
}

void ProgressBar::Finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (enabled_ && !finished_) std::fprintf(stderr, "\n");
  finished_ = true;
}

}  // namespace omnid::sim
