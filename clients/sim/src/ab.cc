#include "omnid/sim/ab.h"

#include <algorithm>
#include <opencv2/imgproc.hpp>

namespace omnid::sim {
namespace {

const cv::Scalar kColors[] = {
    {180, 119, 31}, {14, 127, 255}, {44, 160, 44}, {40, 39, 214}, {189, 103, 148}};

void Text(cv::Mat& img, const std::string& t, cv::Point p, double scale = 0.45) {
  cv::putText(img, t, p, cv::FONT_HERSHEY_SIMPLEX, scale, {0, 0, 0}, 1, cv::LINE_AA);
}

// One panel: series[a][i] in [0, 1] against i.
void Panel(cv::Mat& img, cv::Rect r, const std::vector<std::vector<double>>& series,
           const std::string& label) {
  cv::rectangle(img, r, {0, 0, 0});
  for (int k = 0; k <= 4; ++k) {
    const int y = r.y + r.height - k * r.height / 4;
    cv::line(img, {r.x + 1, y}, {r.x + r.width - 1, y}, {230, 230, 230});
    Text(img, std::to_string(k * 25) + "%", {r.x - 42, y + 5}, 0.4);
  }
  Text(img, label, {r.x, r.y - 8}, 0.5);
  for (size_t a = 0; a < series.size(); ++a) {
    const auto& s = series[a];
    for (size_t i = 1; i < s.size(); ++i) {
      const int n = int(std::max<size_t>(1, s.size() - 1));
      const cv::Point p0(r.x + int(i - 1) * r.width / n, r.y + r.height - int(s[i - 1] * r.height));
      const cv::Point p1(r.x + int(i) * r.width / n, r.y + r.height - int(s[i] * r.height));
      cv::line(img, p0, p1, kColors[a % 5], 2, cv::LINE_AA);
    }
  }
}

}  // namespace

cv::Mat PlotAb(const std::vector<AbEvent>& events, const std::vector<std::string>& arms, int window,
               const std::string& title) {
  const int W = 760, H = 560, L = 60, R = 150;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  Text(img, title, {10, 20}, 0.5);
  std::vector<std::vector<double>> success(arms.size()), share(arms.size());
  std::vector<int> n(arms.size(), 0), k(arms.size(), 0);
  for (size_t i = 0; i < events.size(); ++i) {
    const auto it = std::find(arms.begin(), arms.end(), events[i].arm);
    if (it == arms.end()) continue;
    const size_t a = size_t(it - arms.begin());
    n[a] += 1;
    k[a] += events[i].success;
    const size_t lo = i + 1 > size_t(window) ? i + 1 - size_t(window) : 0;
    for (size_t b = 0; b < arms.size(); ++b) {
      success[b].push_back(n[b] ? double(k[b]) / n[b] : 0.0);
      int in_window = 0;
      for (size_t j = lo; j <= i; ++j) in_window += events[j].arm == arms[b];
      share[b].push_back(double(in_window) / double(i + 1 - lo));
    }
  }
  Panel(img, {L, 60, W - L - R, 200}, success, "success rate (cumulative)");
  Panel(img, {L, 320, W - L - R, 200}, share,
        "share of episodes (last " + std::to_string(window) + ")");
  Text(img, "episodes completed: " + std::to_string(events.size()), {L + 150, H - 12}, 0.45);
  for (size_t a = 0; a < arms.size(); ++a) {
    cv::line(img, {W - R + 15, 80 + int(a) * 22}, {W - R + 40, 80 + int(a) * 22}, kColors[a % 5],
             2);
    Text(img, arms[a], {W - R + 45, 85 + int(a) * 22});
  }
  return img;
}

}  // namespace omnid::sim
