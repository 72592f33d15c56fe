#include "engine/observation.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "engine/rng.h"

namespace omnid {
namespace {

std::string Size(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

bool AllFinite(const float* v, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(v[i])) return false;
  }
  return true;
}

Status CheckSide(const std::string& field, int w, int h, const LimitsConfig& limits) {
  if (w <= 0 || h <= 0) return InvalidArgument(field + ": width and height are required");
  if (w > limits.max_image_side || h > limits.max_image_side)
    return InvalidArgument(field + ": " + Size(w, h) + " exceeds limits.max_image_side (" +
                           std::to_string(limits.max_image_side) + ")");
  return Status::Ok();
}

Status DecodeRgb(const v1::Image& img, const std::string& field, const LimitsConfig& limits,
                 cv::Mat* out) {
  const std::string& data = img.data();
  switch (img.encoding()) {
    case v1::IMAGE_ENCODING_RGB8: {
      const int w = int(img.width()), h = int(img.height());
      if (Status s = CheckSide(field, w, h, limits); !s.ok()) return s;
      const size_t want = size_t(w) * size_t(h) * 3;
      if (data.size() != want) {
        std::string hint;
        if (data.size() == size_t(w) * h * 4) hint = " (4 channels? RGB8 needs 3)";
        else if (data.size() == size_t(w) * h) hint = " (1 channel? RGB8 needs 3)";
        return InvalidArgument(field + ".data: RGB8 " + Size(w, h) + " needs " +
                               std::to_string(want) + " bytes, got " +
                               std::to_string(data.size()) + hint);
      }
      cv::Mat m(h, w, CV_8UC3);
      std::memcpy(m.data, data.data(), want);
      *out = m;
      return Status::Ok();
    }
    case v1::IMAGE_ENCODING_PNG:
    case v1::IMAGE_ENCODING_JPEG: {
      const char* kind = img.encoding() == v1::IMAGE_ENCODING_PNG ? "PNG" : "JPEG";
      if (data.empty()) return InvalidArgument(field + ".data: empty " + std::string(kind));
      cv::Mat buf(1, int(data.size()), CV_8UC1, const_cast<char*>(data.data()));
      cv::Mat m;
      try {
        m = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
      } catch (const cv::Exception&) {
        m.release();
      }
      if (m.empty()) return InvalidArgument(field + ".data: not a decodable " + std::string(kind));
      if (m.depth() != CV_8U)
        return InvalidArgument(field + ": expected 8-bit samples, got " +
                               std::to_string(m.elemSize1() * 8) + "-bit");
      if (m.channels() != 3)
        return InvalidArgument(field + ": expected 3 channels (RGB), got " +
                               std::to_string(m.channels()));
      if (Status s = CheckSide(field, m.cols, m.rows, limits); !s.ok()) return s;
      if ((img.width() != 0 && int(img.width()) != m.cols) ||
          (img.height() != 0 && int(img.height()) != m.rows))
        return InvalidArgument(field + ": declared " + Size(int(img.width()), int(img.height())) +
                               " but the " + kind + " is " + Size(m.cols, m.rows));
      cv::cvtColor(m, *out, cv::COLOR_BGR2RGB);
      return Status::Ok();
    }
    default:
      return InvalidArgument(field + ".encoding: expected RGB8, PNG or JPEG, got " +
                             std::to_string(int(img.encoding())));
  }
}

Status DecodeDepth(const v1::DepthImage& img, const std::string& field,
                   const LimitsConfig& limits, cv::Mat* out) {
  const std::string& data = img.data();
  cv::Mat m;
  switch (img.encoding()) {
    case v1::DEPTH_ENCODING_UINT16_MM:
    case v1::DEPTH_ENCODING_FLOAT32_M: {
      const bool f32 = img.encoding() == v1::DEPTH_ENCODING_FLOAT32_M;
      const int w = int(img.width()), h = int(img.height());
      if (Status s = CheckSide(field, w, h, limits); !s.ok()) return s;
      const size_t want = size_t(w) * size_t(h) * (f32 ? 4 : 2);
      if (data.size() != want)
        return InvalidArgument(field + ".data: " + (f32 ? "FLOAT32_M " : "UINT16_MM ") +
                               Size(w, h) + " needs " + std::to_string(want) + " bytes, got " +
                               std::to_string(data.size()));
      if (f32) {
        m = cv::Mat(h, w, CV_32FC1);
        std::memcpy(m.data, data.data(), want);
        const float* v = m.ptr<float>();
        for (size_t i = 0; i < size_t(w) * h; ++i) {
          if (!std::isfinite(v[i]))
            return InvalidArgument(field + ": non-finite depth at pixel " + std::to_string(i) +
                                   " (use 0 for no return)");
          if (v[i] < 0)
            return InvalidArgument(field + ": negative depth at pixel " + std::to_string(i));
        }
        *out = m;
        return Status::Ok();
      }
      cv::Mat u16(h, w, CV_16UC1);
      std::memcpy(u16.data, data.data(), want);
      u16.convertTo(*out, CV_32FC1, 1e-3);
      return Status::Ok();
    }
    case v1::DEPTH_ENCODING_PNG16_MM: {
      if (data.empty()) return InvalidArgument(field + ".data: empty PNG");
      cv::Mat buf(1, int(data.size()), CV_8UC1, const_cast<char*>(data.data()));
      try {
        m = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
      } catch (const cv::Exception&) {
        m.release();
      }
      if (m.empty()) return InvalidArgument(field + ".data: not a decodable PNG");
      if (m.type() != CV_16UC1)
        return InvalidArgument(field + ": expected a 16-bit single-channel PNG, got " +
                               std::to_string(m.elemSize1() * 8) + "-bit with " +
                               std::to_string(m.channels()) + " channels");
      if (Status s = CheckSide(field, m.cols, m.rows, limits); !s.ok()) return s;
      if ((img.width() != 0 && int(img.width()) != m.cols) ||
          (img.height() != 0 && int(img.height()) != m.rows))
        return InvalidArgument(field + ": declared " + Size(int(img.width()), int(img.height())) +
                               " but the PNG is " + Size(m.cols, m.rows));
      m.convertTo(*out, CV_32FC1, 1e-3);
      return Status::Ok();
    }
    default:
      return InvalidArgument(field + ".encoding: expected UINT16_MM, FLOAT32_M or PNG16_MM, got " +
                             std::to_string(int(img.encoding())));
  }
}

Status DecodeView(const v1::CameraView& v, const std::string& field, const LimitsConfig& limits,
                  DecodedView* out) {
  if (v.has_rgb()) {
    if (Status s = DecodeRgb(v.rgb(), field + ".rgb", limits, &out->rgb); !s.ok()) return s;
  }
  if (v.has_depth()) {
    if (Status s = DecodeDepth(v.depth(), field + ".depth", limits, &out->depth); !s.ok()) return s;
    if (!out->rgb.empty() && out->rgb.size() != out->depth.size())
      return InvalidArgument(field + ".depth: expected " + Size(out->rgb.cols, out->rgb.rows) +
                             " (the size of rgb), got " + Size(out->depth.cols, out->depth.rows));
  }
  if (v.has_intrinsics()) {
    const auto& k = v.intrinsics();
    const float vals[4] = {k.fx(), k.fy(), k.cx(), k.cy()};
    if (!AllFinite(vals, 4)) return InvalidArgument(field + ".intrinsics: non-finite value");
    if (!(k.fx() > 0 && k.fy() > 0))
      return InvalidArgument(field + ".intrinsics: fx and fy must be positive");
    out->has_intrinsics = true;
    out->fx = k.fx();
    out->fy = k.fy();
    out->cx = k.cx();
    out->cy = k.cy();
  }
  if (v.extrinsics_size() != 0) {
    if (v.extrinsics_size() != 16)
      return InvalidArgument(field + ".extrinsics: expected 16 values (4x4 row-major), got " +
                             std::to_string(v.extrinsics_size()));
    if (!AllFinite(v.extrinsics().data(), 16))
      return InvalidArgument(field + ".extrinsics: non-finite value");
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) out->world_from_camera(r, c) = v.extrinsics(r * 4 + c);
  }
  return Status::Ok();
}

const DecodedView* FindView(const DecodedObservation& o, const std::string& cam) {
  auto it = o.views.find(cam);
  return it == o.views.end() ? nullptr : &it->second;
}

// Scale intrinsics for an image resized from (w0, h0) to (w1, h1), pixel-centre preserving.
void ScaledIntrinsics(const DecodedView& v, int w0, int h0, int w1, int h1, float k[4]) {
  const float sx = float(w1) / float(w0), sy = float(h1) / float(h0);
  k[0] = v.fx * sx;
  k[1] = v.fy * sy;
  k[2] = (v.cx + 0.5f) * sx - 0.5f;
  k[3] = (v.cy + 0.5f) * sy - 0.5f;
}

Status CheckAspect(const std::string& field, int w0, int h0, int w1, int h1) {
  const double a0 = double(w0) / h0, a1 = double(w1) / h1;
  if (std::abs(a0 - a1) > 0.01 * a1)
    return InvalidArgument(field + ": expected the aspect ratio of " + Size(w1, h1) + ", got " +
                           Size(w0, h0));
  return Status::Ok();
}

}  // namespace

Status DecodeObservations(const google::protobuf::RepeatedPtrField<v1::Observation>& obs,
                          const ObservationExpectations& expect, const LimitsConfig& limits,
                          ObservationBundle* out) {
  const int n = obs.size();
  if (n == 0) return InvalidArgument("observations: empty; expected at least " +
                                     std::to_string(expect.n_steps) + " (n_obs_steps)");
  if (n > limits.max_history)
    return InvalidArgument("observations: " + std::to_string(n) +
                           " observations exceed limits.max_history (" +
                           std::to_string(limits.max_history) + ")");
  if (n < expect.n_steps)
    return InvalidArgument("observations: expected at least " + std::to_string(expect.n_steps) +
                           " (n_obs_steps), got " + std::to_string(n));
  out->steps.clear();
  out->first_index = n - expect.n_steps;
  for (int i = n - expect.n_steps; i < n; ++i) {
    const v1::Observation& o = obs[i];
    const std::string field = "observations[" + std::to_string(i) + "]";
    DecodedObservation d;
    if (o.views_size() > limits.max_views)
      return InvalidArgument(field + ".views: " + std::to_string(o.views_size()) +
                             " views exceed limits.max_views (" +
                             std::to_string(limits.max_views) + ")");
    // Decode in name order so error messages do not depend on map iteration order.
    std::vector<std::string> names;
    for (const auto& kv : o.views()) names.push_back(kv.first);
    std::sort(names.begin(), names.end());
    for (const auto& name : names) {
      DecodedView v;
      const std::string vf = field + ".views[\"" + name + "\"]";
      if (Status s = DecodeView(o.views().at(name), vf, limits, &v); !s.ok()) return s;
      d.views.emplace(name, std::move(v));
    }
    if (o.proprio_size() > 0) {
      if (expect.proprio_dim >= 0 && o.proprio_size() != expect.proprio_dim)
        return InvalidArgument(field + ".proprio: expected " + std::to_string(expect.proprio_dim) +
                               " values, got " + std::to_string(o.proprio_size()));
      if (!AllFinite(o.proprio().data(), size_t(o.proprio_size())))
        return InvalidArgument(field + ".proprio: non-finite value");
      d.proprio.assign(o.proprio().begin(), o.proprio().end());
    }
    long long extra_values = 0;
    for (const auto& [name, t] : o.extra()) {
      const std::string ef = field + ".extra[\"" + name + "\"]";
      long long count = 1;
      for (int64_t s : t.shape()) {
        if (s < 0) return InvalidArgument(ef + ".shape: negative dimension");
        count *= s;
      }
      if (t.shape_size() == 0) count = t.values_size();
      if (count != t.values_size())
        return InvalidArgument(ef + ": shape holds " + std::to_string(count) + " values, got " +
                               std::to_string(t.values_size()));
      extra_values += t.values_size();
      if (extra_values > limits.max_extra_values)
        return InvalidArgument(ef + ": extra tensors exceed limits.max_extra_values (" +
                               std::to_string(limits.max_extra_values) + ")");
      if (!AllFinite(t.values().data(), size_t(t.values_size())))
        return InvalidArgument(ef + ": non-finite value");
      d.extra[name].assign(t.values().begin(), t.values().end());
    }
    out->steps.push_back(std::move(d));
  }
  return Status::Ok();
}

void UnprojectDepth(const DecodedView& view, const std::array<float, 3>& lo,
                    const std::array<float, 3>& hi, std::vector<Eigen::Vector3f>* points) {
  const cv::Mat& d = view.depth;
  const Eigen::Matrix3f R = view.world_from_camera.block<3, 3>(0, 0);
  const Eigen::Vector3f t = view.world_from_camera.block<3, 1>(0, 3);
  for (int v = 0; v < d.rows; ++v) {
    const float* row = d.ptr<float>(v);
    for (int u = 0; u < d.cols; ++u) {
      const float z = row[u];
      if (!(z > 0)) continue;
      const Eigen::Vector3f pc((float(u) - view.cx) * z / view.fx, (float(v) - view.cy) * z / view.fy, z);
      const Eigen::Vector3f pw = R * pc + t;
      if (pw.x() < lo[0] || pw.y() < lo[1] || pw.z() < lo[2] || pw.x() > hi[0] ||
          pw.y() > hi[1] || pw.z() > hi[2])
        continue;
      points->push_back(pw);
    }
  }
}

Status PrepareInputs(const std::vector<InputSpec>& specs, const ObservationBundle& bundle,
                     const std::string& consumer, std::vector<PreparedInput>* out,
                     std::string* missing) {
  missing->clear();
  out->clear();
  const int64_t T = int64_t(bundle.steps.size());
  for (const InputSpec& spec : specs) {
    PreparedInput p;
    switch (spec.kind) {
      case OMNID_INPUT_RGB:
      case OMNID_INPUT_DEPTH:
      case OMNID_INPUT_CAMERA: {
        const std::string& cam = spec.cameras[0];
        const bool rgb = spec.kind == OMNID_INPUT_RGB, depth = spec.kind == OMNID_INPUT_DEPTH;
        const int H = spec.height, W = spec.width;
        if (rgb) {
          p.dtype = OMNID_DTYPE_U8;
          p.shape = {T, H, W, 3};
          p.u8.resize(size_t(T) * H * W * 3);
        } else {
          p.shape = depth ? std::vector<int64_t>{T, H, W} : std::vector<int64_t>{T, 20};
          p.f32.resize(size_t(T) * (depth ? size_t(H) * W : 20));
        }
        for (int64_t s = 0; s < T; ++s) {
          const DecodedView* v = FindView(bundle.steps[size_t(s)], cam);
          const cv::Mat* img = v == nullptr ? nullptr : (rgb ? &v->rgb : &v->depth);
          if (spec.kind == OMNID_INPUT_CAMERA && v != nullptr)
            img = !v->rgb.empty() ? &v->rgb : &v->depth;
          if (img == nullptr || img->empty()) {
            *missing = "camera '" + cam + "' " + (rgb ? "rgb" : depth ? "depth" : "image") + " missing";
            return Status::Ok();
          }
          const std::string field = "observations[" + std::to_string(s + bundle.first_index) + "].views[\"" + cam + "\"]";
          if (Status st = CheckAspect(field + (rgb ? ".rgb" : ".depth"), img->cols, img->rows, W, H); !st.ok())
            return st;
          if (spec.kind == OMNID_INPUT_CAMERA) {
            if (!v->has_intrinsics)
              return InvalidArgument(field + ".intrinsics: required by '" + consumer + "'");
            float* dst = p.f32.data() + s * 20;
            ScaledIntrinsics(*v, img->cols, img->rows, W, H, dst);
            for (int r = 0; r < 4; ++r)
              for (int c = 0; c < 4; ++c) dst[4 + r * 4 + c] = v->world_from_camera(r, c);
            continue;
          }
          cv::Mat resized;
          if (img->cols == W && img->rows == H) {
            resized = *img;
          } else {
            cv::resize(*img, resized, cv::Size(W, H), 0, 0, rgb ? cv::INTER_AREA : cv::INTER_NEAREST);
          }
          if (rgb) {
            const size_t n = size_t(H) * W * 3;
            std::memcpy(p.u8.data() + s * n, resized.isContinuous() ? resized.data : resized.clone().data, n);
          } else {
            const size_t n = size_t(H) * W;
            cv::Mat c = resized.isContinuous() ? resized : resized.clone();
            std::memcpy(p.f32.data() + s * n, c.ptr<float>(), n * sizeof(float));
          }
        }
        break;
      }
      case OMNID_INPUT_POINTCLOUD: {
        const int N = spec.num_points;
        p.shape = {T, N, 3};
        p.f32.assign(size_t(T) * N * 3, 0.0f);
        for (int64_t s = 0; s < T; ++s) {
          std::vector<Eigen::Vector3f> pts;
          for (const std::string& cam : spec.cameras) {
            const DecodedView* v = FindView(bundle.steps[size_t(s)], cam);
            if (v == nullptr || v->depth.empty()) {
              *missing = "camera '" + cam + "' depth missing";
              return Status::Ok();
            }
            if (!v->has_intrinsics)
              return InvalidArgument("observations[" + std::to_string(s + bundle.first_index) + "].views[\"" + cam +
                                     "\"].intrinsics: required for the point cloud of '" +
                                     consumer + "'");
            UnprojectDepth(*v, spec.bounds_min, spec.bounds_max, &pts);
          }
          if (pts.empty()) continue;  // no valid return in the workspace: zeros
          // Sample N points without replacement (or cycle when fewer), seeded per request so the
          // same request always sees the same cloud.
          Rng rng(bundle.seed * 0x9E3779B97F4A7C15ull + uint64_t(s) + 1);
          std::vector<uint32_t> idx(pts.size());
          for (size_t i = 0; i < idx.size(); ++i) idx[i] = uint32_t(i);
          const size_t take = std::min(idx.size(), size_t(N));
          for (size_t i = 0; i < take; ++i) {
            const size_t j = i + size_t(rng.Next() % (idx.size() - i));
            std::swap(idx[i], idx[j]);
          }
          float* dst = p.f32.data() + s * N * 3;
          for (int i = 0; i < N; ++i) {
            const Eigen::Vector3f& q = pts[idx[size_t(i) % take]];
            dst[i * 3 + 0] = q.x();
            dst[i * 3 + 1] = q.y();
            dst[i * 3 + 2] = q.z();
          }
        }
        break;
      }
      case OMNID_INPUT_PROPRIO:
      case OMNID_INPUT_EXTRA: {
        const bool proprio = spec.kind == OMNID_INPUT_PROPRIO;
        p.shape = {T, spec.length};
        p.f32.resize(size_t(T) * spec.length);
        for (int64_t s = 0; s < T; ++s) {
          const DecodedObservation& o = bundle.steps[size_t(s)];
          const std::vector<float>* v = nullptr;
          if (proprio) {
            v = o.proprio.empty() ? nullptr : &o.proprio;
          } else {
            auto it = o.extra.find(spec.name);
            v = it == o.extra.end() ? nullptr : &it->second;
          }
          if (v == nullptr) {
            *missing = proprio ? std::string("proprio missing") : "extra '" + spec.name + "' missing";
            return Status::Ok();
          }
          if (int(v->size()) != spec.length)
            return InvalidArgument("observations[" + std::to_string(s + bundle.first_index) + "]." +
                                   (proprio ? std::string("proprio") : "extra[\"" + spec.name + "\"]") +
                                   ": expected " + std::to_string(spec.length) + " values, got " +
                                   std::to_string(v->size()));
          std::copy(v->begin(), v->end(), p.f32.begin() + s * spec.length);
        }
        break;
      }
    }
    out->push_back(std::move(p));
  }
  return Status::Ok();
}

}  // namespace omnid
