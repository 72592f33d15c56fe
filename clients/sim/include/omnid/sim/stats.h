// Summary statistics for rollouts: binomial confidence intervals and latency percentiles.
#pragma once

#include <utility>
#include <vector>

namespace omnid::sim {

/// Wilson score interval for `successes` out of `n` (z = 1.96 gives 95%). n = 0 gives (0, 1).
std::pair<double, double> WilsonInterval(int successes, int n, double z = 1.959963984540054);

/// Percentile q in [0, 100] with linear interpolation between order statistics (numpy's default).
/// Empty input gives 0.
double Percentile(std::vector<double> values, double q);

}  // namespace omnid::sim
