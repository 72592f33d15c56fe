// The GEMM peak omnid-bench-expert compares the dp_native plugin with: an Eigen float product
// built with the same flags as the plugin library in use. Built once per ISA the plugin is built
// for (a module per ISA, so that no Eigen code of one ISA is linked beside another's).
#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <thread>
#include <vector>

// GFLOP/s of `threads` concurrent m x k by k x n products (the best of repeated runs lasting
// at least min_time_s together).
extern "C" __attribute__((visibility("default"))) double omnid_bench_gemm_gflops(
    int m, int k, int n, int threads, double min_time_s) {
  std::vector<Eigen::MatrixXf> a, b, c;
  for (int i = 0; i < threads; ++i) {
    a.push_back(Eigen::MatrixXf::Random(m, k));
    b.push_back(Eigen::MatrixXf::Random(k, n));
    c.push_back(Eigen::MatrixXf::Zero(m, n));
  }
  const int reps = std::max(1, int(2e8 / (2.0 * m * k * n)));
  auto run = [&](int i) {
    for (int r = 0; r < reps; ++r) c[size_t(i)].noalias() = a[size_t(i)] * b[size_t(i)];
  };
  using Clock = std::chrono::steady_clock;
  double best = 1e30;
  const auto start = Clock::now();
  for (int it = 0;
       it < 6 || std::chrono::duration<double>(Clock::now() - start).count() < min_time_s; ++it) {
    const auto t0 = Clock::now();
    std::vector<std::thread> ts;
    for (int i = 1; i < threads; ++i) ts.emplace_back(run, i);
    run(0);
    for (auto& t : ts) t.join();
    if (it > 0) best = std::min(best, std::chrono::duration<double>(Clock::now() - t0).count());
  }
  return 2.0 * m * k * n * reps * threads / best / 1e9;
}
