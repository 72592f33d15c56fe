// ThreadPool: a fixed set of worker threads that, with the calling thread, run the indices of one
// job at a time. run() may be called from several threads at once (the plugin is thread-safe, so
// the server may encode one batch while it predicts another): a caller that finds the workers
// busy with another job runs its own job alone on its thread instead of waiting.
//
// A network runs one job per layer, so the hand-offs are frequent: a worker that finishes a job
// polls for the next for kSpin before it sleeps, and the caller polls for the workers to finish
// before it sleeps, as OpenMP runtimes do (their block time). Waking a sleeping thread costs tens
// to hundreds of microseconds on this machine's virtual CPUs, more than a layer's work at batch 1,
// so the caller never waits for a worker to wake: it runs the indices itself, and a worker that
// wakes after the last one was taken stays out of the job.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace omnid::dp_native {

class ThreadPool {
 public:
  // `threads` counts the caller: 1 means no workers, everything runs on the caller.
  explicit ThreadPool(int threads) {
    for (int i = 1; i < threads; ++i) workers_.emplace_back([this] { work(); });
  }
  ~ThreadPool() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_ = true;
    }
    wake_.notify_all();
    for (auto& t : workers_) t.join();
  }
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int size() const { return int(workers_.size()) + 1; }

  // Runs fn(i) for every i in [0, n) and returns when all have finished; rethrows the first
  // exception any of them threw. The caller waits only for the workers that joined the job: one
  // still asleep when the caller has run every index stays out, so a cold worker never delays a
  // small job by the time it takes to wake.
  void run(int n, const std::function<void(int)>& fn) {
    if (n <= 0) return;
    std::unique_lock<std::mutex> owner(run_mu_, std::try_to_lock);
    if (n == 1 || workers_.empty() || !owner.owns_lock()) {
      for (int i = 0; i < n; ++i) fn(i);
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      job_ = &fn;
      n_ = n;
      next_.store(0);
      error_ = nullptr;
      generation_.fetch_add(1, std::memory_order_release);
    }
    wake_.notify_all();
    drain(fn, n);
    {
      std::lock_guard<std::mutex> lock(mu_);
      job_ = nullptr;  // every index is taken: a worker that has not joined yet stays out
    }
    poll([this] { return running_.load(std::memory_order_acquire) == 0; });
    std::unique_lock<std::mutex> lock(mu_);
    done_.wait(lock, [this] { return running_.load() == 0; });
    if (error_) std::rethrow_exception(error_);
  }

 private:
  static constexpr std::chrono::microseconds kSpin{50};

  // Polls `ready` for up to kSpin; whether it became true.
  template <typename Ready>
  static bool poll(Ready ready) {
    const auto until = std::chrono::steady_clock::now() + kSpin;
    for (int k = 0;; ++k) {
      if (ready()) return true;
      if ((k & 63) == 63 && std::chrono::steady_clock::now() > until) return false;
#if defined(__x86_64__) || defined(__i386__)
      __builtin_ia32_pause();
#endif
    }
  }

  void drain(const std::function<void(int)>& fn, int n) {
    for (int i = next_.fetch_add(1); i < n; i = next_.fetch_add(1)) {
      try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mu_);
        if (!error_) error_ = std::current_exception();
      }
    }
  }

  void work() {
    uint64_t seen = 0;
    for (;;) {
      const std::function<void(int)>* job;
      int n;
      poll([&] {
        return stop_.load(std::memory_order_acquire) ||
               generation_.load(std::memory_order_acquire) != seen;
      });
      {
        std::unique_lock<std::mutex> lock(mu_);
        wake_.wait(lock, [&] { return stop_.load() || generation_.load() != seen; });
        if (stop_.load()) return;
        seen = generation_.load();
        job = job_;
        if (job == nullptr) continue;  // woke after the caller had run every index
        n = n_;
        running_.fetch_add(1);
      }
      drain(*job, n);
      std::lock_guard<std::mutex> lock(mu_);
      if (running_.fetch_sub(1) == 1) done_.notify_one();
    }
  }

  std::vector<std::thread> workers_;
  std::mutex run_mu_;  // held by the caller whose job the workers run
  std::mutex mu_;      // job_, n_, error_, and the waits
  std::condition_variable wake_, done_;
  const std::function<void(int)>* job_ = nullptr;
  int n_ = 0;
  std::atomic<int> running_{0}, next_{0};  // workers inside the current job; its next index
  std::atomic<uint64_t> generation_{0};
  std::atomic<bool> stop_{false};
  std::exception_ptr error_;
};

}  // namespace omnid::dp_native
