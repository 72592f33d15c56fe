// Weight sweeps: the same episodes (same seeds) rolled out through the server at every point of a
// grid of expert weights, per variant; written as CSV and drawn as success rate (Wilson 95%)
// against the first expert's weight, one curve per variant (a ternary map for three experts).
#pragma once

#include <map>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "omnid/sim/rollout.h"

namespace omnid::sim {

using WeightPoint = std::map<std::string, double>;

/// Two experts: w_A = 0, step, ..., 1 and w_B = 1 - w_A. Three: the simplex grid with that step.
/// Returns {} and *error for other counts or a step outside (0, 1].
std::vector<WeightPoint> WeightGrid(const std::vector<std::string>& experts, double step,
                                    std::string* error);

struct SweepResult {
  std::string variant;
  WeightPoint weights;
  RolloutSummary summary;
};

bool WriteSweepCsv(const std::string& path, const std::vector<std::string>& experts,
                   const std::vector<SweepResult>& results, std::string* error);

/// The picture: for two experts, success against w_A with Wilson bars, a curve per variant; for
/// three, one ternary panel per variant with each point coloured by its success rate.
cv::Mat PlotSweep(const std::vector<std::string>& experts, const std::vector<SweepResult>& results,
                  const std::string& title);

}  // namespace omnid::sim
