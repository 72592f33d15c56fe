#include "engine/image_decode.h"

#include <cmath>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace omnid {
namespace {

std::string Size(int64_t w, int64_t h) {
  return std::to_string(w) + "x" + std::to_string(h);
}

Status CheckSide(const std::string& field, int64_t w, int64_t h, const LimitsConfig& limits) {
  if (w <= 0 || h <= 0) return InvalidArgument(field + ": width and height are required");
  if (w > limits.max_image_side || h > limits.max_image_side)
    return InvalidArgument(field + ": " + Size(w, h) + " exceeds limits.max_image_side (" +
                           std::to_string(limits.max_image_side) + ")");
  return Status::Ok();
}

uint32_t Be32(const unsigned char* p) {
  return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | p[3];
}
uint16_t Be16(const unsigned char* p) {
  return uint16_t((p[0] << 8) | p[1]);
}

Status CheckDeclared(const std::string& field, const EncodedImage& img, int w, int h,
                     const char* kind) {
  if ((img.width != 0 && int64_t(img.width) != w) || (img.height != 0 && int64_t(img.height) != h))
    return InvalidArgument(field + ": declared " + Size(img.width, img.height) + " but the " +
                           kind + " is " + Size(w, h));
  return Status::Ok();
}

cv::Mat Imdecode(std::string_view data) {
  cv::Mat buf(1, int(data.size()), CV_8UC1, const_cast<char*>(data.data()));
  try {
    return cv::imdecode(buf, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception&) {
    return cv::Mat();
  }
}

// Measures a PNG or JPEG from its header and checks it before decoding.
Status ProbeCompressed(const EncodedImage& img, bool png, const std::string& field,
                       const LimitsConfig& limits, PixelBudget* budget, ImageHeader* hdr) {
  const char* kind = png ? "PNG" : "JPEG";
  if (img.data.empty()) return InvalidArgument(field + ".data: empty " + std::string(kind));
  if (!(png ? ReadPngHeader(img.data, hdr) : ReadJpegHeader(img.data, hdr)))
    return InvalidArgument(field + ".data: not a decodable " + std::string(kind));
  if (Status s = CheckSide(field, hdr->width, hdr->height, limits); !s.ok()) return s;
  if (Status s = CheckDeclared(field, img, hdr->width, hdr->height, kind); !s.ok()) return s;
  return budget->Take(field, hdr->width, hdr->height);
}

}  // namespace

Status DecodeRgb(const EncodedImage& img, const std::string& field, const LimitsConfig& limits,
                 PixelBudget* budget, cv::Mat* out) {
  const std::string_view data = img.data;
  switch (RgbEncoding(img.encoding)) {
    case RgbEncoding::kRgb8: {
      const int64_t w = img.width, h = img.height;
      if (Status s = CheckSide(field, w, h, limits); !s.ok()) return s;
      const size_t want = size_t(w) * size_t(h) * 3;
      if (data.size() != want) {
        std::string hint;
        if (data.size() == size_t(w * h * 4))
          hint = " (4 channels? RGB8 needs 3)";
        else if (data.size() == size_t(w * h))
          hint = " (1 channel? RGB8 needs 3)";
        return InvalidArgument(field + ".data: RGB8 " + Size(w, h) + " needs " +
                               std::to_string(want) + " bytes, got " + std::to_string(data.size()) +
                               hint);
      }
      if (Status s = budget->Take(field, w, h); !s.ok()) return s;
      cv::Mat m(int(h), int(w), CV_8UC3);
      std::memcpy(m.data, data.data(), want);
      *out = m;
      return Status::Ok();
    }
    case RgbEncoding::kPng:
    case RgbEncoding::kJpeg: {
      const bool png = RgbEncoding(img.encoding) == RgbEncoding::kPng;
      const char* kind = png ? "PNG" : "JPEG";
      ImageHeader hdr;
      if (Status s = ProbeCompressed(img, png, field, limits, budget, &hdr); !s.ok()) return s;
      if (hdr.bit_depth != 8)
        return InvalidArgument(field + ": expected 8-bit samples, got " +
                               std::to_string(hdr.bit_depth) + "-bit");
      if (hdr.channels != 3)
        return InvalidArgument(field + ": expected 3 channels (RGB), got " +
                               std::to_string(hdr.channels));
      cv::Mat m = Imdecode(data);
      if (m.empty()) return InvalidArgument(field + ".data: not a decodable " + std::string(kind));
      if (m.depth() != CV_8U)
        return InvalidArgument(field + ": expected 8-bit samples, got " +
                               std::to_string(m.elemSize1() * 8) + "-bit");
      if (m.channels() != 3)
        return InvalidArgument(field + ": expected 3 channels (RGB), got " +
                               std::to_string(m.channels()));
      if (m.cols != hdr.width || m.rows != hdr.height)
        return InvalidArgument(field + ": the " + std::string(kind) + " header says " +
                               Size(hdr.width, hdr.height) + " but it decodes to " +
                               Size(m.cols, m.rows));
      cv::cvtColor(m, *out, cv::COLOR_BGR2RGB);
      return Status::Ok();
    }
    default:
      return InvalidArgument(field + ".encoding: expected RGB8, PNG or JPEG, got " +
                             std::to_string(img.encoding));
  }
}

Status DecodeDepth(const EncodedImage& img, const std::string& field, const LimitsConfig& limits,
                   PixelBudget* budget, cv::Mat* out) {
  const std::string_view data = img.data;
  switch (DepthEncoding(img.encoding)) {
    case DepthEncoding::kUint16Mm:
    case DepthEncoding::kFloat32M: {
      const bool f32 = DepthEncoding(img.encoding) == DepthEncoding::kFloat32M;
      const int64_t w = img.width, h = img.height;
      if (Status s = CheckSide(field, w, h, limits); !s.ok()) return s;
      const size_t want = size_t(w) * size_t(h) * (f32 ? 4 : 2);
      if (data.size() != want)
        return InvalidArgument(field + ".data: " + (f32 ? "FLOAT32_M " : "UINT16_MM ") +
                               Size(w, h) + " needs " + std::to_string(want) + " bytes, got " +
                               std::to_string(data.size()));
      if (Status s = budget->Take(field, w, h); !s.ok()) return s;
      if (f32) {
        cv::Mat m(int(h), int(w), CV_32FC1);
        std::memcpy(m.data, data.data(), want);
        const float* v = m.ptr<float>();
        for (size_t i = 0; i < size_t(w * h); ++i) {
          if (!std::isfinite(v[i]))
            return InvalidArgument(field + ": non-finite depth at pixel " + std::to_string(i) +
                                   " (use 0 for no return)");
          if (v[i] < 0)
            return InvalidArgument(field + ": negative depth at pixel " + std::to_string(i));
        }
        *out = m;
        return Status::Ok();
      }
      cv::Mat u16(int(h), int(w), CV_16UC1);
      std::memcpy(u16.data, data.data(), want);
      u16.convertTo(*out, CV_32FC1, 1e-3);
      return Status::Ok();
    }
    case DepthEncoding::kPng16Mm: {
      ImageHeader hdr;
      if (Status s = ProbeCompressed(img, true, field, limits, budget, &hdr); !s.ok()) return s;
      if (hdr.bit_depth != 16 || hdr.channels != 1)
        return InvalidArgument(field + ": expected a 16-bit single-channel PNG, got " +
                               std::to_string(hdr.bit_depth) + "-bit with " +
                               std::to_string(hdr.channels) + " channels");
      cv::Mat m = Imdecode(data);
      if (m.empty()) return InvalidArgument(field + ".data: not a decodable PNG");
      if (m.type() != CV_16UC1)
        return InvalidArgument(field + ": expected a 16-bit single-channel PNG, got " +
                               std::to_string(m.elemSize1() * 8) + "-bit with " +
                               std::to_string(m.channels()) + " channels");
      if (m.cols != hdr.width || m.rows != hdr.height)
        return InvalidArgument(field + ": the PNG header says " + Size(hdr.width, hdr.height) +
                               " but it decodes to " + Size(m.cols, m.rows));
      m.convertTo(*out, CV_32FC1, 1e-3);
      return Status::Ok();
    }
    default:
      return InvalidArgument(field + ".encoding: expected UINT16_MM, FLOAT32_M or PNG16_MM, got " +
                             std::to_string(img.encoding));
  }
}

Status PixelBudget::Take(const std::string& field, int64_t w, int64_t h) {
  used += w * h;  // w, h <= max_image_side, so no overflow
  if (limit > 0 && used > limit)
    return InvalidArgument(field +
                           ": the request's images hold more than limits.max_request_pixels (" +
                           std::to_string(limit) + ") pixels");
  return Status::Ok();
}

bool ReadPngHeader(std::string_view data, ImageHeader* out) {
  static const unsigned char kSig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (data.size() < 33) return false;
  const auto* p = reinterpret_cast<const unsigned char*>(data.data());
  if (std::memcmp(p, kSig, 8) != 0 || std::memcmp(p + 12, "IHDR", 4) != 0) return false;
  const uint32_t w = Be32(p + 16), h = Be32(p + 20);
  if (w == 0 || h == 0 || w > (1u << 30) || h > (1u << 30)) return false;
  out->width = int(w);
  out->height = int(h);
  out->bit_depth = p[24];
  switch (p[25]) {
    case 0: out->channels = 1; break;
    case 2: out->channels = 3; break;
    case 3:
      out->channels = 3;
      out->bit_depth = 8;
      break;  // palette: decoded to 8-bit RGB
    case 4: out->channels = 2; break;
    case 6: out->channels = 4; break;
    default: return false;
  }
  return true;
}

bool ReadJpegHeader(std::string_view data, ImageHeader* out) {
  const auto* p = reinterpret_cast<const unsigned char*>(data.data());
  const size_t n = data.size();
  if (n < 4 || p[0] != 0xFF || p[1] != 0xD8) return false;
  size_t i = 2;
  while (i + 4 <= n) {
    if (p[i] != 0xFF) return false;
    const unsigned char m = p[i + 1];
    if (m == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    if (m == 0xD8 || m == 0x01 || (m >= 0xD0 && m <= 0xD7)) {  // markers without a length
      i += 2;
      continue;
    }
    const size_t len = Be16(p + i + 2);
    if (len < 2 || i + 2 + len > n) return false;
    const bool sof = (m >= 0xC0 && m <= 0xCF) && m != 0xC4 && m != 0xC8 && m != 0xCC;
    if (sof) {
      if (len < 8) return false;
      out->bit_depth = p[i + 4];
      out->height = Be16(p + i + 5);
      out->width = Be16(p + i + 7);
      out->channels = p[i + 9];
      return out->width > 0 && out->height > 0;
    }
    if (m == 0xDA || m == 0xD9) return false;  // scan data before any frame header
    i += 2 + len;
  }
  return false;
}

Status DecodeMask(const EncodedImage& img, const std::string& field, const LimitsConfig& limits,
                  PixelBudget* budget, cv::Mat* out) {
  const std::string_view data = img.data;
  switch (MaskEncoding(img.encoding)) {
    case MaskEncoding::kLabel8: {
      const int64_t w = img.width, h = img.height;
      if (Status s = CheckSide(field, w, h, limits); !s.ok()) return s;
      const size_t want = size_t(w) * size_t(h);
      if (data.size() != want)
        return InvalidArgument(field + ".data: LABEL8 " + Size(w, h) + " needs " +
                               std::to_string(want) + " bytes, got " + std::to_string(data.size()));
      if (Status s = budget->Take(field, w, h); !s.ok()) return s;
      cv::Mat m(int(h), int(w), CV_8UC1);
      std::memcpy(m.data, data.data(), want);
      *out = m;
      return Status::Ok();
    }
    case MaskEncoding::kPng: {
      ImageHeader hdr;
      if (Status s = ProbeCompressed(img, true, field, limits, budget, &hdr); !s.ok()) return s;
      if (hdr.bit_depth != 8 || hdr.channels != 1)
        return InvalidArgument(field + ": expected an 8-bit single-channel PNG of labels, got " +
                               std::to_string(hdr.bit_depth) + "-bit with " +
                               std::to_string(hdr.channels) + " channels");
      cv::Mat m = Imdecode(data);
      if (m.empty()) return InvalidArgument(field + ".data: not a decodable PNG");
      if (m.type() != CV_8UC1)
        return InvalidArgument(field + ": expected an 8-bit single-channel PNG of labels");
      if (m.cols != hdr.width || m.rows != hdr.height)
        return InvalidArgument(field + ": the PNG header says " + Size(hdr.width, hdr.height) +
                               " but it decodes to " + Size(m.cols, m.rows));
      *out = m;
      return Status::Ok();
    }
    default:
      return InvalidArgument(field + ".encoding: expected LABEL8 or PNG, got " +
                             std::to_string(img.encoding));
  }
}

}  // namespace omnid
