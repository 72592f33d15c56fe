#include "engine/observation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "engine/rng.h"
#include "engine/session_frames.h"

namespace omnid {
namespace {

std::string Size(int64_t w, int64_t h) {
  return std::to_string(w) + "x" + std::to_string(h);
}

bool AllFinite(const float* v, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(v[i])) return false;
  }
  return true;
}

Status DecodeView(const ViewInput& v, const std::string& field, const LimitsConfig& limits,
                  PixelBudget* budget, DecodedView* out) {
  if (v.rgb.present) {
    if (Status s = DecodeRgb(v.rgb, field + ".rgb", limits, budget, &out->rgb); !s.ok()) return s;
    out->rgb_size = out->rgb.size();
  }
  if (v.depth.present) {
    if (Status s = DecodeDepth(v.depth, field + ".depth", limits, budget, &out->depth); !s.ok())
      return s;
    out->depth_size = out->depth.size();
    if (!out->rgb.empty() && out->rgb.size() != out->depth.size())
      return InvalidArgument(field + ".depth: expected " + Size(out->rgb.cols, out->rgb.rows) +
                             " (the size of rgb), got " + Size(out->depth.cols, out->depth.rows));
  }
  if (v.mask.present) {
    if (Status s = DecodeMask(v.mask, field + ".mask", limits, budget, &out->mask); !s.ok())
      return s;
    out->mask_size = out->mask.size();
    const cv::Mat& ref = !out->rgb.empty() ? out->rgb : out->depth;
    if (!ref.empty() && ref.size() != out->mask.size())
      return InvalidArgument(field + ".mask: expected " + Size(ref.cols, ref.rows) +
                             " (the size of " + (!out->rgb.empty() ? "rgb" : "depth") + "), got " +
                             Size(out->mask.cols, out->mask.rows));
  }
  if (v.has_intrinsics) {
    const float* k = v.intrinsics;
    if (!AllFinite(k, 4)) return InvalidArgument(field + ".intrinsics: non-finite value");
    if (!(k[0] > 0 && k[1] > 0))
      return InvalidArgument(field + ".intrinsics: fx and fy must be positive");
    out->has_intrinsics = true;
    out->fx = k[0];
    out->fy = k[1];
    out->cx = k[2];
    out->cy = k[3];
  }
  if (!v.extrinsics.empty()) {
    if (v.extrinsics.size() != 16)
      return InvalidArgument(field + ".extrinsics: expected 16 values (4x4 row-major), got " +
                             std::to_string(v.extrinsics.size()));
    if (!AllFinite(v.extrinsics.data(), 16))
      return InvalidArgument(field + ".extrinsics: non-finite value");
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) out->world_from_camera(r, c) = v.extrinsics[size_t(r * 4 + c)];
    out->has_extrinsics = true;
  }
  return Status::Ok();
}

Status DecodeExtra(const TensorInput& t, const std::string& ef, const LimitsConfig& limits,
                   int64_t* total, std::vector<float>* out) {
  // The shape's product is computed against the limit as it grows, so it cannot overflow.
  int64_t count = 1;
  for (int64_t s : t.shape) {
    if (s < 0) return InvalidArgument(ef + ".shape: negative dimension");
    if (s > 0 && count > limits.max_extra_values / s)
      return InvalidArgument(ef + ".shape: more than limits.max_extra_values (" +
                             std::to_string(limits.max_extra_values) + ") values");
    count *= s;
  }
  if (t.shape.empty()) count = t.count;
  if (count != t.count)
    return InvalidArgument(ef + ": shape holds " + std::to_string(count) + " values, got " +
                           std::to_string(t.count));
  *total += t.count;
  if (*total > limits.max_extra_values)
    return InvalidArgument(ef + ": extra tensors exceed limits.max_extra_values (" +
                           std::to_string(limits.max_extra_values) + ")");
  if (!AllFinite(t.values, size_t(t.count))) return InvalidArgument(ef + ": non-finite value");
  out->assign(t.values, t.values + t.count);
  return Status::Ok();
}

Status DecodeOne(const ObservationInput& o, const std::string& field,
                 const ObservationExpectations& expect, const LimitsConfig& limits,
                 PixelBudget* budget, DecodedObservation* d) {
  if (int64_t(o.views.size()) > limits.max_views)
    return InvalidArgument(field + ".views: " + std::to_string(o.views.size()) +
                           " views exceed limits.max_views (" + std::to_string(limits.max_views) +
                           ")");
  // Decode in name order so error messages do not depend on the client's map order.
  std::vector<const ViewInput*> views;
  for (const auto& v : o.views) views.push_back(&v);
  std::sort(views.begin(), views.end(),
            [](const ViewInput* a, const ViewInput* b) { return a->name < b->name; });
  for (const ViewInput* v : views) {
    DecodedView dv;
    if (Status s = DecodeView(*v, field + ".views[\"" + v->name + "\"]", limits, budget, &dv);
        !s.ok())
      return s;
    d->views.emplace(v->name, std::move(dv));
  }
  if (o.proprio_count > 0) {
    if (expect.proprio_dim >= 0 && o.proprio_count != expect.proprio_dim)
      return InvalidArgument(field + ".proprio: expected " + std::to_string(expect.proprio_dim) +
                             " values, got " + std::to_string(o.proprio_count));
    if (!AllFinite(o.proprio, size_t(o.proprio_count)))
      return InvalidArgument(field + ".proprio: non-finite value");
    d->proprio.assign(o.proprio, o.proprio + o.proprio_count);
  }
  int64_t extra_values = 0;
  for (const TensorInput& t : o.extra) {
    if (Status s = DecodeExtra(t, field + ".extra[\"" + t.name + "\"]", limits, &extra_values,
                               &d->extra[t.name]);
        !s.ok())
      return s;
  }
  d->frame_id = o.frame_id;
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

// A world-from-camera transform must be rigid: an orthonormal rotation (within 1e-3) and a last
// row of 0 0 0 1.
Status CheckRigid(const Eigen::Matrix4f& m, const std::string& field) {
  if (std::abs(m(3, 0)) > 1e-6f || std::abs(m(3, 1)) > 1e-6f || std::abs(m(3, 2)) > 1e-6f ||
      std::abs(m(3, 3) - 1.0f) > 1e-6f)
    return InvalidArgument(field + ": the last row must be 0 0 0 1");
  const Eigen::Matrix3f r = m.block<3, 3>(0, 0);
  const float err = (r.transpose() * r - Eigen::Matrix3f::Identity()).cwiseAbs().maxCoeff();
  if (err > 1e-3f || r.determinant() < 0)
    return InvalidArgument(
        field + ": the rotation is not orthonormal (|R^T R - I| = " + std::to_string(err) +
        (r.determinant() < 0 ? ", a reflection" : "") + ")");
  return Status::Ok();
}

std::string StepField(int64_t s, const ObservationBundle& b, const std::string& cam) {
  return "observations[" + std::to_string(s + b.first_index) + "].views[\"" + cam + "\"]";
}

// One step of a CAMERA input: fx fy cx cy for the image resized to W x H, then the extrinsics.
Status PrepareCamera(const DecodedView& v, cv::Size img, int W, int H, const std::string& field,
                     const std::string& consumer, float* dst) {
  if (!v.has_intrinsics)
    return InvalidArgument(field + ".intrinsics: required by '" + consumer + "'");
  if (!v.has_extrinsics)
    return InvalidArgument(field + ".extrinsics: required by '" + consumer +
                           "', which projects into the world frame");
  if (Status st = CheckRigid(v.world_from_camera, field + ".extrinsics"); !st.ok()) return st;
  ScaledIntrinsics(v, img.width, img.height, W, H, dst);
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) dst[4 + r * 4 + c] = v.world_from_camera(r, c);
  return Status::Ok();
}

// The full-size image of one kind of one view (re-decoding a session's frame if its pixels were
// released).
Status FullImage(ObservationBundle& b, size_t s, const std::string& cam, int kind,
                 const cv::Mat** out) {
  PreparedFrame& f = *b.steps[s];
  if (!f.pixels) {
    if (!b.redecode) return Internal("a prepared frame lost its pixels");
    if (Status st = b.redecode(s); !st.ok()) return st;
    ++b.counts.decoded;
  }
  const DecodedView* v = FindView(f.obs, cam);
  *out = kind == OMNID_INPUT_RGB ? &v->rgb : kind == OMNID_INPUT_MASK ? &v->mask : &v->depth;
  return Status::Ok();
}

// Step s's image of this kind at W x H, resized once per frame and size whoever asks.
Status ResizedImage(ObservationBundle& b, size_t s, const std::string& cam, int kind, int W, int H,
                    const cv::Mat** out) {
  PreparedFrame& f = *b.steps[s];
  const PreparedFrame::ImageKey key{cam, kind, W, H};
  auto it = f.images.find(key);
  if (it == f.images.end()) {
    const cv::Mat* img = nullptr;
    if (Status st = FullImage(b, s, cam, kind, &img); !st.ok()) return st;
    cv::Mat resized;
    if (img->cols == W && img->rows == H) {
      resized = *img;
    } else {  // labels resize nearest (so they stay labels), colours by area, depth nearest
      cv::resize(*img, resized, cv::Size(W, H), 0, 0,
                 kind == OMNID_INPUT_RGB ? cv::INTER_AREA : cv::INTER_NEAREST);
      ++b.counts.resized;
    }
    if (!resized.isContinuous()) resized = resized.clone();
    it = f.images.emplace(key, resized).first;
  }
  *out = &it->second;
  return Status::Ok();
}

const char* KindName(int kind) {
  switch (kind) {
    case OMNID_INPUT_RGB: return "rgb";
    case OMNID_INPUT_DEPTH: return "depth";
    case OMNID_INPUT_MASK: return "mask";
  }
  return "image";
}

void ShapeImageInput(const InputSpec& spec, int64_t T, PreparedInput* p) {
  const int H = spec.height, W = spec.width;
  const bool rgb = spec.kind == OMNID_INPUT_RGB, mask = spec.kind == OMNID_INPUT_MASK;
  if (rgb || mask) {
    p->dtype = OMNID_DTYPE_U8;
    p->shape = rgb ? std::vector<int64_t>{T, H, W, 3} : std::vector<int64_t>{T, H, W};
    p->u8.resize(size_t(T) * size_t(H) * size_t(W) * (rgb ? 3 : 1));
  } else if (spec.kind == OMNID_INPUT_DEPTH) {
    p->shape = {T, H, W};
    p->f32.resize(size_t(T) * size_t(H) * size_t(W));
  } else {
    p->shape = {T, 20};
    p->f32.resize(size_t(T) * 20);
  }
}

// RGB, DEPTH, MASK and CAMERA inputs of one camera.
Status PrepareImage(const InputSpec& spec, ObservationBundle& bundle, const std::string& consumer,
                    PreparedInput* p, std::string* missing) {
  const int64_t T = int64_t(bundle.steps.size());
  const std::string& cam = spec.cameras[0];
  const int kind = spec.kind, H = spec.height, W = spec.width;
  ShapeImageInput(spec, T, p);
  for (int64_t s = 0; s < T; ++s) {
    const DecodedView* v = FindView(bundle.steps[size_t(s)]->obs, cam);
    cv::Size full;
    if (v != nullptr)
      full = kind == OMNID_INPUT_RGB     ? v->rgb_size
             : kind == OMNID_INPUT_MASK  ? v->mask_size
             : kind == OMNID_INPUT_DEPTH ? v->depth_size
                                         : (!v->rgb_size.empty() ? v->rgb_size : v->depth_size);
    if (full.empty()) {
      *missing = "camera '" + cam + "' " + KindName(kind) + " missing";
      return Status::Ok();
    }
    const std::string field = StepField(s, bundle, cam);
    const char* suffix = kind == OMNID_INPUT_RGB    ? ".rgb"
                         : kind == OMNID_INPUT_MASK ? ".mask"
                                                    : ".depth";
    if (Status st = CheckAspect(field + suffix, full.width, full.height, W, H); !st.ok()) return st;
    if (kind == OMNID_INPUT_CAMERA) {
      if (Status st = PrepareCamera(*v, full, W, H, field, consumer, p->f32.data() + s * 20);
          !st.ok())
        return st;
      continue;
    }
    const cv::Mat* img = nullptr;
    if (Status st = ResizedImage(bundle, size_t(s), cam, kind, W, H, &img); !st.ok()) return st;
    const size_t n = size_t(H) * size_t(W);
    if (kind == OMNID_INPUT_DEPTH) {
      std::memcpy(p->f32.data() + size_t(s) * n, img->ptr<float>(), n * sizeof(float));
    } else {
      const size_t bytes = n * (kind == OMNID_INPUT_RGB ? 3 : 1);
      std::memcpy(p->u8.data() + size_t(s) * bytes, img->data, bytes);
    }
  }
  return Status::Ok();
}

// Step s's world-frame points of one camera inside the workspace, unprojected once per frame.
Status CameraPoints(ObservationBundle& b, size_t s, const std::string& cam, const InputSpec& spec,
                    const std::vector<Eigen::Vector3f>** out) {
  PreparedFrame& f = *b.steps[s];
  const PreparedFrame::CloudKey key{cam,
                                    {spec.bounds_min[0], spec.bounds_min[1], spec.bounds_min[2],
                                     spec.bounds_max[0], spec.bounds_max[1], spec.bounds_max[2]}};
  auto it = f.clouds.find(key);
  if (it == f.clouds.end()) {
    const cv::Mat* depth = nullptr;
    if (Status st = FullImage(b, s, cam, OMNID_INPUT_DEPTH, &depth); !st.ok()) return st;
    std::vector<Eigen::Vector3f> pts;
    UnprojectDepth(*FindView(f.obs, cam), spec.bounds_min, spec.bounds_max, &pts);
    ++b.counts.unprojected;
    it = f.clouds.emplace(key, std::move(pts)).first;
  }
  *out = &it->second;
  return Status::Ok();
}

// N of `pts` drawn without replacement (or cycled when fewer) with `rng`, into dst [N, 3].
void Subsample(const std::vector<Eigen::Vector3f>& pts, int N, Rng rng, float* dst) {
  std::vector<uint32_t> idx(pts.size());
  for (size_t i = 0; i < idx.size(); ++i) idx[i] = uint32_t(i);
  const size_t take = std::min(idx.size(), size_t(N));
  for (size_t i = 0; i < take; ++i) {
    const size_t j = i + size_t(rng.Next() % (idx.size() - i));
    std::swap(idx[i], idx[j]);
  }
  for (int i = 0; i < N; ++i) {
    const Eigen::Vector3f& q = pts[idx[size_t(i) % take]];
    dst[i * 3 + 0] = q.x();
    dst[i * 3 + 1] = q.y();
    dst[i * 3 + 2] = q.z();
  }
}

// Step s's cloud of `spec`'s cameras; Ok with *missing set when a camera's depth is absent.
Status StepCloud(const InputSpec& spec, ObservationBundle& bundle, int64_t s,
                 const std::string& consumer, std::vector<Eigen::Vector3f>* pts,
                 std::string* missing) {
  for (const std::string& cam : spec.cameras) {
    const DecodedView* v = FindView(bundle.steps[size_t(s)]->obs, cam);
    if (v == nullptr || v->depth_size.empty()) {
      *missing = "camera '" + cam + "' depth missing";
      return Status::Ok();
    }
    if (!v->has_intrinsics)
      return InvalidArgument(StepField(s, bundle, cam) +
                             ".intrinsics: required for the point cloud of '" + consumer + "'");
    if (!v->has_extrinsics)
      return InvalidArgument(StepField(s, bundle, cam) +
                             ".extrinsics: required for the point cloud of '" + consumer +
                             "' (its points are in the world frame)");
    const std::vector<Eigen::Vector3f>* cam_pts = nullptr;
    if (Status st = CameraPoints(bundle, size_t(s), cam, spec, &cam_pts); !st.ok()) return st;
    pts->insert(pts->end(), cam_pts->begin(), cam_pts->end());
  }
  return Status::Ok();
}

Status PreparePointCloud(const InputSpec& spec, ObservationBundle& bundle,
                         const std::string& consumer, PreparedInput* p, std::string* missing) {
  const int64_t T = int64_t(bundle.steps.size());
  const int N = spec.num_points;
  p->shape = {T, N, 3};
  p->f32.assign(size_t(T) * size_t(N) * 3, 0.0f);
  std::string cams;
  for (const std::string& c : spec.cameras) cams += c + ",";
  const PreparedFrame::SampleKey key{cams,
                                     {spec.bounds_min[0], spec.bounds_min[1], spec.bounds_min[2],
                                      spec.bounds_max[0], spec.bounds_max[1], spec.bounds_max[2]},
                                     N};
  for (int64_t s = 0; s < T; ++s) {
    PreparedFrame& f = *bundle.steps[size_t(s)];
    float* dst = p->f32.data() + size_t(s) * size_t(N) * 3;
    if (auto it = f.samples.find(key); f.session_frame && it != f.samples.end()) {
      std::copy(it->second.begin(), it->second.end(), dst);
      continue;
    }
    std::vector<Eigen::Vector3f> pts;
    if (Status st = StepCloud(spec, bundle, s, consumer, &pts, missing);
        !st.ok() || !missing->empty())
      return st;
    // Seeded per request and step so the same request always sees the same cloud; a session
    // frame once, from the request that first prepared it.
    if (f.session_frame && !f.has_cloud_seed) {
      f.cloud_seed = bundle.seed;
      f.has_cloud_seed = true;
    }
    const uint64_t seed = f.session_frame ? f.cloud_seed : bundle.seed;
    const uint64_t step = f.session_frame ? 0 : uint64_t(s);
    if (!pts.empty()) Subsample(pts, N, Rng(seed * 0x9E3779B97F4A7C15ull + step + 1), dst);
    if (f.session_frame) f.samples[key].assign(dst, dst + size_t(N) * 3);
  }
  return Status::Ok();
}

Status PrepareVector(const InputSpec& spec, const ObservationBundle& bundle, PreparedInput* p,
                     std::string* missing) {
  const int64_t T = int64_t(bundle.steps.size());
  const bool proprio = spec.kind == OMNID_INPUT_PROPRIO;
  p->shape = {T, spec.length};
  p->f32.resize(size_t(T) * size_t(spec.length));
  for (int64_t s = 0; s < T; ++s) {
    const DecodedObservation& o = bundle.steps[size_t(s)]->obs;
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
    std::copy(v->begin(), v->end(), p->f32.begin() + s * spec.length);
  }
  return Status::Ok();
}

}  // namespace

void PreparedFrame::ReleasePixels() {
  for (auto& [name, v] : obs.views) {
    v.rgb = cv::Mat();
    v.depth = cv::Mat();
    v.mask = cv::Mat();
  }
  pixels = false;
}

Status DecodeObservations(const std::vector<ObservationInput>& obs,
                          const ObservationExpectations& expect, const LimitsConfig& limits,
                          ObservationBundle* out, SessionFrames* session) {
  const int64_t n = int64_t(obs.size());
  if (n == 0)
    return InvalidArgument("observations: empty; expected at least " +
                           std::to_string(expect.n_steps) + " (n_obs_steps)");
  if (n > limits.max_history)
    return InvalidArgument("observations: " + std::to_string(n) +
                           " observations exceed limits.max_history (" +
                           std::to_string(limits.max_history) + ")");
  if (n < expect.n_steps)
    return InvalidArgument("observations: expected at least " + std::to_string(expect.n_steps) +
                           " (n_obs_steps), got " + std::to_string(n));
  out->steps.clear();
  out->first_index = int(n - expect.n_steps);
  const auto start = std::chrono::steady_clock::now();
  PixelBudget budget{0, limits.max_request_pixels};
  for (int64_t i = n - expect.n_steps; i < n; ++i) {
    const ObservationInput& o = obs[size_t(i)];
    std::shared_ptr<PreparedFrame> f =
        session != nullptr && o.frame_id != 0 ? session->Find(o.frame_id) : nullptr;
    if (f != nullptr && f->validated) {
      ++out->counts.reused_frames;
    } else {
      f = std::make_shared<PreparedFrame>();
      if (Status s = DecodeOne(o, "observations[" + std::to_string(i) + "]", expect, limits,
                               &budget, &f->obs);
          !s.ok())
        return s;
      f->pixels = f->validated = true;
      f->session_frame = session != nullptr && o.frame_id != 0;
      for (const auto& [name, v] : f->obs.views)
        out->counts.decoded += int(!v.rgb.empty()) + int(!v.depth.empty()) + int(!v.mask.empty());
      if (session != nullptr && o.frame_id != 0) session->Insert(o.frame_id, f);
    }
    out->steps.push_back(std::move(f));
  }
  out->counts.decode_s +=
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  out->redecode = [&obs, expect, &limits, out](size_t s) {
    const size_t i = size_t(out->first_index) + s;
    PixelBudget b{0, limits.max_request_pixels};
    PreparedFrame& f = *out->steps[s];
    DecodedObservation d;
    if (Status st =
            DecodeOne(obs[i], "observations[" + std::to_string(i) + "]", expect, limits, &b, &d);
        !st.ok())
      return st;
    for (auto& [name, v] : d.views) f.obs.views[name] = std::move(v);
    f.pixels = true;
    return Status::Ok();
  };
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
      const Eigen::Vector3f pc((float(u) - view.cx) * z / view.fx,
                               (float(v) - view.cy) * z / view.fy, z);
      const Eigen::Vector3f pw = R * pc + t;
      if (pw.x() < lo[0] || pw.y() < lo[1] || pw.z() < lo[2] || pw.x() > hi[0] || pw.y() > hi[1] ||
          pw.z() > hi[2])
        continue;
      points->push_back(pw);
    }
  }
}

Status PrepareInputs(const std::vector<InputSpec>& specs, ObservationBundle& bundle,
                     const std::string& consumer, std::vector<PreparedInput>* out,
                     std::string* missing) {
  const auto start = std::chrono::steady_clock::now();
  struct Timer {  // counted however this returns
    std::chrono::steady_clock::time_point t0;
    double* into;
    ~Timer() {
      *into += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
  } timer{start, &bundle.counts.prepare_s};
  missing->clear();
  out->clear();
  for (const InputSpec& spec : specs) {
    PreparedInput p;
    Status s;
    switch (spec.kind) {
      case OMNID_INPUT_RGB:
      case OMNID_INPUT_DEPTH:
      case OMNID_INPUT_MASK:
      case OMNID_INPUT_CAMERA: s = PrepareImage(spec, bundle, consumer, &p, missing); break;
      case OMNID_INPUT_POINTCLOUD:
        s = PreparePointCloud(spec, bundle, consumer, &p, missing);
        break;
      case OMNID_INPUT_PROPRIO:
      case OMNID_INPUT_EXTRA: s = PrepareVector(spec, bundle, &p, missing); break;
    }
    if (!s.ok()) return s;
    if (!missing->empty()) return Status::Ok();
    out->push_back(std::move(p));
  }
  return Status::Ok();
}

}  // namespace omnid
