// MemoryTrimmer: hands memory the allocator holds free back to the kernel every `period`.
//
// A hostile or merely large request (a message near limits.max_request_bytes, a batch of big
// images) leaves freed buffers in glibc's per-thread arenas, which it keeps: measured with 32 MiB
// messages refused by the transport, the server's RSS rose 62 -> 176 MiB and stayed there.
// malloc_trim(0) returns the free pages of every arena (madvise), so the resident set follows what
// is in use. Without glibc this does nothing.
#pragma once

#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace omnid {

class MemoryTrimmer {
 public:
  explicit MemoryTrimmer(std::chrono::milliseconds period) : period_(period) {
    thread_ = std::thread([this] {
      std::unique_lock<std::mutex> lock(mu_);
      while (!cv_.wait_for(lock, period_, [this] { return stop_; })) {
#if defined(__GLIBC__)
        malloc_trim(0);
#endif
      }
    });
  }
  ~MemoryTrimmer() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  MemoryTrimmer(const MemoryTrimmer&) = delete;
  MemoryTrimmer& operator=(const MemoryTrimmer&) = delete;

 private:
  const std::chrono::milliseconds period_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::thread thread_;
};

}  // namespace omnid
