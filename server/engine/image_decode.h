// Decoding of one encoded image (raw RGB8 / uint16 / float32 / label8, PNG, JPEG, 16-bit PNG depth,
// 8-bit PNG masks) with
// its checks: a PNG or JPEG is measured from its header (PNG IHDR, JPEG SOF) and refused if it is
// larger than limits.max_image_side or would take the request past limits.max_request_pixels
// before any pixel is decoded, so a small file that declares a huge image allocates nothing.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <string_view>

#include "common/status.h"
#include "config/server_config.h"
#include "engine/request.h"

namespace omnid {

// The size an encoded image declares in its header, without decoding it.
struct ImageHeader {
  int width = 0, height = 0, channels = 0, bit_depth = 0;
};
bool ReadPngHeader(std::string_view data, ImageHeader* out);
bool ReadJpegHeader(std::string_view data, ImageHeader* out);

// Pixels decoded so far in one request, against limits.max_request_pixels.
struct PixelBudget {
  int64_t used = 0, limit = 0;
  Status Take(const std::string& field, int64_t w, int64_t h);
};

// RGB as CV_8UC3 in RGB order; depth as CV_32FC1 metres. Errors name `field`.
Status DecodeRgb(const EncodedImage& img, const std::string& field, const LimitsConfig& limits,
                 PixelBudget* budget, cv::Mat* out);
Status DecodeDepth(const EncodedImage& img, const std::string& field, const LimitsConfig& limits,
                   PixelBudget* budget, cv::Mat* out);
// A semantic mask as CV_8UC1 labels (0 = background), raw LABEL8 or an 8-bit one-channel PNG.
Status DecodeMask(const EncodedImage& img, const std::string& field, const LimitsConfig& limits,
                  PixelBudget* budget, cv::Mat* out);

}  // namespace omnid
