#include "omnid/sim/pictures.h"

#include <algorithm>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace omnid::sim {

namespace {

cv::Mat RgbToBgr(const CameraView& v) {
  cv::Mat rgb(v.intrinsics.height, v.intrinsics.width, CV_8UC3,
              const_cast<std::uint8_t*>(v.rgb.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

cv::Mat DepthToBgr(const CameraView& v) {
  constexpr float kNear = 0.2f, kFar = 1.3f;
  cv::Mat grey(v.intrinsics.height, v.intrinsics.width, CV_8UC1);
  cv::Mat missing(v.intrinsics.height, v.intrinsics.width, CV_8UC1, cv::Scalar(0));
  for (int r = 0; r < grey.rows; ++r) {
    for (int c = 0; c < grey.cols; ++c) {
      const float z = v.depth[r * grey.cols + c];
      grey.at<std::uint8_t>(r, c) =
          static_cast<std::uint8_t>(255.f * std::clamp((z - kNear) / (kFar - kNear), 0.f, 1.f));
      if (z <= 0.f) missing.at<std::uint8_t>(r, c) = 255;
    }
  }
  cv::Mat bgr;
  cv::applyColorMap(grey, bgr, cv::COLORMAP_TURBO);
  bgr.setTo(cv::Scalar(0, 0, 0), missing);
  return bgr;
}

// The RGB with each mask label tinted (1 red, 2 blue, others green) and the rest darkened.
cv::Mat MaskToBgr(const CameraView& v) {
  cv::Mat out = RgbToBgr(v) * 0.35;
  static const cv::Vec3b kTint[3] = {{60, 60, 255}, {255, 120, 40}, {60, 220, 60}};
  for (int r = 0; r < out.rows; ++r)
    for (int c = 0; c < out.cols; ++c) {
      const int label = v.mask[static_cast<size_t>(r * out.cols + c)];
      if (label > 0) out.at<cv::Vec3b>(r, c) = kTint[std::min(label, 3) - 1];
    }
  return out;
}

}  // namespace

cv::Mat ComposeViews(const ObservationFrame& frame, int scale, bool with_depth,
                     const std::string& label) {
  std::vector<cv::Mat> top, bottom, masks;
  if (frame.views.empty()) return cv::Mat();
  // Every view at the first view's size times `scale` (a camera may be rendered larger).
  const cv::Size size(frame.views[0].intrinsics.width * scale,
                      frame.views[0].intrinsics.height * scale);
  for (const CameraView& v : frame.views) {
    cv::Mat rgb, depth, mask;
    cv::resize(RgbToBgr(v), rgb, size, 0, 0, cv::INTER_NEAREST);
    const double font = 0.2 * std::max(1, scale);
    const std::string text = label.empty() ? v.name : label + " " + v.name;
    cv::putText(rgb, text, {3, 6 + static_cast<int>(8 * std::max(1, scale) * font)},
                cv::FONT_HERSHEY_SIMPLEX, font * 0.9, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    top.push_back(rgb);
    if (with_depth) {
      cv::resize(DepthToBgr(v), depth, size, 0, 0, cv::INTER_NEAREST);
      bottom.push_back(depth);
      if (!v.mask.empty()) {
        cv::resize(MaskToBgr(v), mask, size, 0, 0, cv::INTER_NEAREST);
        masks.push_back(mask);
      }
    }
  }
  cv::Mat a, b;
  cv::hconcat(top, a);
  if (!with_depth) return a;
  cv::hconcat(bottom, b);
  cv::Mat out;
  cv::vconcat(a, b, out);
  if (masks.size() == top.size()) {  // a third row: the semantic masks over the images
    cv::Mat m;
    cv::hconcat(masks, m);
    cv::vconcat(out, m, out);
  }
  return out;
}

cv::Mat StackRows(const std::vector<cv::Mat>& rows) {
  int width = 0;
  for (const auto& r : rows) width = std::max(width, r.cols);
  std::vector<cv::Mat> padded;
  for (const auto& r : rows) {
    cv::Mat p;
    cv::copyMakeBorder(r, p, 0, 0, 0, width - r.cols, cv::BORDER_CONSTANT, cv::Scalar(0, 0, 0));
    padded.push_back(p);
  }
  cv::Mat out;
  if (!padded.empty()) cv::vconcat(padded, out);
  return out;
}

bool VideoRecorder::Add(const cv::Mat& bgr) {
  if (!writer_.isOpened()) {
    writer_.open(path_, cv::VideoWriter::fourcc('m', 'p', '4', 'v'), fps_, bgr.size());
    if (!writer_.isOpened()) return false;
  }
  writer_.write(bgr);
  ++frames_;
  return true;
}

bool WritePng(const std::string& path, const cv::Mat& bgr) {
  return !bgr.empty() && cv::imwrite(path, bgr);
}

}  // namespace omnid::sim
