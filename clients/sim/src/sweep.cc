#include "omnid/sim/sweep.h"

#include <cmath>
#include <fstream>
#include <iomanip>
#include <opencv2/imgproc.hpp>
#include <sstream>

namespace omnid::sim {
namespace {

const cv::Scalar kColors[] = {{180, 119, 31},  {14, 127, 255}, {44, 160, 44},   {40, 39, 214},
                              {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127}};

std::string Fmt(double v, int digits = 2) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

void Text(cv::Mat& img, const std::string& t, cv::Point p, double scale = 0.45,
          cv::Scalar color = {0, 0, 0}) {
  cv::putText(img, t, p, cv::FONT_HERSHEY_SIMPLEX, scale, color, 1, cv::LINE_AA);
}

cv::Mat PlotCurves(const std::vector<std::string>& experts, const std::vector<SweepResult>& results,
                   const std::string& title) {
  const int W = 720, H = 480, L = 70, R = 170, T = 40, B = 60;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  const int pw = W - L - R, ph = H - T - B;
  auto X = [&](double w) { return L + int(std::lround(w * pw)); };
  auto Y = [&](double s) { return T + int(std::lround((1.0 - s) * ph)); };
  for (int i = 0; i <= 10; ++i) {
    const double v = i / 10.0;
    cv::line(img, {X(v), T + ph}, {X(v), T + ph + 5}, {0, 0, 0});
    cv::line(img, {L - 5, Y(v)}, {L, Y(v)}, {0, 0, 0});
    cv::line(img, {L + 1, Y(v)}, {L + pw - 1, Y(v)}, {235, 235, 235});
    if (i % 2 == 0) {
      Text(img, Fmt(v, 1), {X(v) - 10, T + ph + 20});
      Text(img, Fmt(v, 1), {L - 40, Y(v) + 5});
    }
  }
  cv::rectangle(img, {L, T}, {L + pw, T + ph}, {0, 0, 0}, 1);
  Text(img, "weight of " + experts[0] + " (" + experts[1] + " = 1 - w)", {L + pw / 2 - 130, H - 15},
       0.5);
  Text(img, "success", {8, T - 6}, 0.5);
  Text(img, title, {L, 18}, 0.55);
  std::vector<std::string> variants;
  for (const auto& r : results) {
    if (std::find(variants.begin(), variants.end(), r.variant) == variants.end())
      variants.push_back(r.variant);
  }
  for (size_t v = 0; v < variants.size(); ++v) {
    const cv::Scalar c = kColors[v % 8];
    std::vector<cv::Point> line;
    for (const auto& r : results) {
      if (r.variant != variants[v]) continue;
      const double w = r.weights.at(experts[0]);
      const int x = X(w) + int(v) * 3 - int(variants.size()) * 3 / 2;  // dodge the bars
      cv::line(img, {x, Y(r.summary.wilson_low)}, {x, Y(r.summary.wilson_high)}, c, 1);
      cv::line(img, {x - 3, Y(r.summary.wilson_low)}, {x + 3, Y(r.summary.wilson_low)}, c, 1);
      cv::line(img, {x - 3, Y(r.summary.wilson_high)}, {x + 3, Y(r.summary.wilson_high)}, c, 1);
      line.push_back({x, Y(r.summary.success_rate)});
    }
    for (size_t i = 1; i < line.size(); ++i) cv::line(img, line[i - 1], line[i], c, 2, cv::LINE_AA);
    for (const auto& p : line) cv::circle(img, p, 3, c, cv::FILLED, cv::LINE_AA);
    cv::line(img, {L + pw + 15, T + 20 + int(v) * 22}, {L + pw + 40, T + 20 + int(v) * 22}, c, 2);
    Text(img, variants[v], {L + pw + 45, T + 25 + int(v) * 22});
  }
  Text(img, "bars: Wilson 95%", {L + pw + 15, T + 30 + int(variants.size()) * 22}, 0.4,
       {90, 90, 90});
  return img;
}

cv::Mat PlotTernary(const std::vector<std::string>& experts,
                    const std::vector<SweepResult>& results, const std::string& title) {
  std::vector<std::string> variants;
  for (const auto& r : results) {
    if (std::find(variants.begin(), variants.end(), r.variant) == variants.end())
      variants.push_back(r.variant);
  }
  const int P = 320, n = int(variants.size());
  cv::Mat img(P + 70, std::max(1, n) * P, CV_8UC3, cv::Scalar(255, 255, 255));
  Text(img, title + "  (colour: success rate, blue 0 .. red 1)", {10, 20}, 0.5);
  for (int v = 0; v < n; ++v) {
    const cv::Point2d a(v * P + 30, P + 30), b(v * P + P - 30, P + 30), c(v * P + P / 2.0, 60);
    cv::line(img, a, b, {0, 0, 0});
    cv::line(img, b, c, {0, 0, 0});
    cv::line(img, c, a, {0, 0, 0});
    Text(img, experts[0], c + cv::Point2d(-20, -8));
    Text(img, experts[1], a + cv::Point2d(-20, 20));
    Text(img, experts[2], b + cv::Point2d(-20, 20));
    Text(img, variants[size_t(v)], {v * P + 10, P + 60}, 0.5);
    for (const auto& r : results) {
      if (r.variant != variants[size_t(v)]) continue;
      const double w0 = r.weights.at(experts[0]), w1 = r.weights.at(experts[1]),
                   w2 = r.weights.at(experts[2]);
      const cv::Point2d p = c * w0 + a * w1 + b * w2;
      const double s = r.summary.success_rate;
      const cv::Scalar col(255 * (1 - s), 60, 255 * s);
      cv::circle(img, p, 12, col, cv::FILLED, cv::LINE_AA);
      Text(img, Fmt(s, 2), p + cv::Point2d(-14, 26), 0.35);
    }
  }
  return img;
}

}  // namespace

std::vector<WeightPoint> WeightGrid(const std::vector<std::string>& experts, double step,
                                    std::string* error) {
  if (!(step > 0 && step <= 1)) {
    *error = "--grid: expected a step in (0, 1], got " + std::to_string(step);
    return {};
  }
  const int k = int(std::lround(1.0 / step));
  if (std::abs(k * step - 1.0) > 1e-6) {
    *error = "--grid: 1 must be a multiple of the step, got " + std::to_string(step);
    return {};
  }
  std::vector<WeightPoint> out;
  if (experts.size() == 2) {
    for (int i = 0; i <= k; ++i)
      out.push_back({{experts[0], double(i) / k}, {experts[1], double(k - i) / k}});
  } else if (experts.size() == 3) {
    for (int i = 0; i <= k; ++i)
      for (int j = 0; i + j <= k; ++j)
        out.push_back({{experts[0], double(i) / k},
                       {experts[1], double(j) / k},
                       {experts[2], double(k - i - j) / k}});
  } else {
    *error = "--experts: a sweep takes two or three experts, got " + std::to_string(experts.size());
  }
  return out;
}

bool WriteSweepCsv(const std::string& path, const std::vector<std::string>& experts,
                   const std::vector<SweepResult>& results, std::string* error) {
  std::ofstream f(path);
  if (!f) {
    *error = "cannot write " + path;
    return false;
  }
  f << "variant";
  for (const auto& e : experts) f << ",w_" << e;
  f << ",episodes,successes,success_rate,ci95_low,ci95_high,mean_length,latency_p50_ms,latency_p95_"
       "ms,errors,subgoals\n";
  for (const auto& r : results) {
    f << r.variant;
    for (const auto& e : experts) f << "," << r.weights.at(e);
    const auto& s = r.summary;
    f << "," << s.episodes.size() << "," << s.successes << "," << s.success_rate << ","
      << s.wilson_low << "," << s.wilson_high << "," << s.mean_length << "," << s.latency_p50_ms
      << "," << s.latency_p95_ms << "," << s.failed_with_error << "," << s.subgoals << "\n";
  }
  return bool(f);
}

cv::Mat PlotSweep(const std::vector<std::string>& experts, const std::vector<SweepResult>& results,
                  const std::string& title) {
  return experts.size() == 3 ? PlotTernary(experts, results, title)
                             : PlotCurves(experts, results, title);
}

}  // namespace omnid::sim
