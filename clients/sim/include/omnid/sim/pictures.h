// Pictures and videos of observation frames: all cameras side by side (RGB above, depth below).
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/videoio.hpp>
#include <string>
#include <vector>

#include "omnid/sim/observation.h"

namespace omnid::sim {

/// One BGR image: each camera's RGB in a row, and its depth (turbo colour map over 0.2-1.3 m,
/// missing readings black) below when with_depth. Each pixel is scaled by `scale` (nearest).
/// Labels name the cameras when `label` is not empty (it is written first). With masks rendered
/// (EnvConfig::masks) and with_depth, a third row shows each view's mask over its image.
cv::Mat ComposeViews(const ObservationFrame& frame, int scale, bool with_depth,
                     const std::string& label = "");

/// Stacks images (same width) vertically, or pads narrower ones.
cv::Mat StackRows(const std::vector<cv::Mat>& rows);

/// Writes an MP4 (fourcc mp4v) of composed frames. Thread contract: one thread.
class VideoRecorder {
 public:
  explicit VideoRecorder(std::string path, double fps = 10.0) : path_(std::move(path)), fps_(fps) {}
  /// Opens the file at the first frame; returns false when OpenCV cannot write it.
  bool Add(const cv::Mat& bgr);
  void Close() { writer_.release(); }
  int frames() const { return frames_; }

 private:
  std::string path_;
  double fps_;
  cv::VideoWriter writer_;
  int frames_ = 0;
};

/// Writes a PNG; false on failure.
bool WritePng(const std::string& path, const cv::Mat& bgr);

}  // namespace omnid::sim
