// Pictures of an A/B run: each arm's success rate (cumulative) and share of new episodes (sliding
// window) against episodes completed, in completion order.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace omnid::sim {

struct AbEvent {
  std::string arm;
  bool success = false;
};

cv::Mat PlotAb(const std::vector<AbEvent>& events, const std::vector<std::string>& arms, int window,
               const std::string& title);

}  // namespace omnid::sim
