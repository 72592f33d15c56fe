#include "service/warmup.h"

#include <chrono>
#include <condition_variable>
#include <cstring>
#include <mutex>

namespace omnid {
namespace {

// Backing bytes of one synthetic observation (the engine's inputs are views into them).
struct SyntheticFrame {
  std::vector<std::string> images;
  std::vector<float> proprio;
  std::vector<std::vector<float>> extras;
  ObservationInput obs;
};

// The largest size any consumer declares for each camera, and what it reads.
struct CameraNeed {
  int width = 64, height = 64;
  bool rgb = false, depth = false, mask = false;
};

std::map<std::string, CameraNeed> Cameras(const Policy& p) {
  std::map<std::string, CameraNeed> out;
  auto add = [&](const InputSpec& in) {
    for (const std::string& cam : in.cameras) {
      CameraNeed& c = out[cam];
      if (in.width * in.height > c.width * c.height) {
        c.width = in.width;
        c.height = in.height;
      }
      c.rgb = c.rgb || in.kind == OMNID_INPUT_RGB || in.kind == OMNID_INPUT_CAMERA;
      c.depth = c.depth || in.kind == OMNID_INPUT_DEPTH || in.kind == OMNID_INPUT_POINTCLOUD;
      c.mask = c.mask || in.kind == OMNID_INPUT_MASK;
    }
  };
  for (size_t e = 0; e < p.num_experts(); ++e)
    for (const InputSpec& in : p.expert(e).spec().inputs) add(in);
  for (const auto& g : p.gates())
    for (const InputSpec& in : g->inputs()) add(in);
  return out;
}

EncodedImage Raw(int encoding, const CameraNeed& c, const std::string& bytes) {
  return EncodedImage{true, encoding, uint32_t(c.width), uint32_t(c.height), bytes};
}

void MakeFrame(const Policy& p, uint64_t salt, SyntheticFrame* f) {
  for (const auto& [name, c] : Cameras(p)) {
    ViewInput v;
    v.name = name;
    const size_t px = size_t(c.width) * size_t(c.height);
    if (c.rgb) {
      std::string& b = f->images.emplace_back(px * 3, '\0');
      for (size_t i = 0; i < b.size(); ++i) b[i] = char((i * 31 + salt * 7) & 0xff);
    }
    if (c.depth) {
      std::string& b = f->images.emplace_back(px * 4, '\0');
      const float metres = 0.6f;
      for (size_t i = 0; i < px; ++i) std::memcpy(b.data() + 4 * i, &metres, 4);
    }
    if (c.mask) f->images.emplace_back(px, '\0');
    v.has_intrinsics = true;
    v.intrinsics[0] = v.intrinsics[1] = float(c.width);
    v.intrinsics[2] = float(c.width - 1) / 2;
    v.intrinsics[3] = float(c.height - 1) / 2;
    v.extrinsics = {1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0.8f, 0, 0, 0, 1};  // looking down
    f->obs.views.push_back(std::move(v));
  }
  // Views are filled after every image exists (string_views into a stable vector).
  size_t k = 0;
  const std::map<std::string, CameraNeed> cameras = Cameras(p);
  for (auto& v : f->obs.views) {
    const CameraNeed& c = cameras.at(v.name);
    if (c.rgb) v.rgb = Raw(int(RgbEncoding::kRgb8), c, f->images[k++]);
    if (c.depth) v.depth = Raw(int(DepthEncoding::kFloat32M), c, f->images[k++]);
    if (c.mask) v.mask = Raw(int(MaskEncoding::kLabel8), c, f->images[k++]);
  }
  f->proprio.assign(size_t(std::max(p.proprio_dim(), 0)), 0.0f);
  f->obs.proprio = f->proprio.data();
  f->obs.proprio_count = int64_t(f->proprio.size());
}

Status WarmPolicy(Batcher& batcher, std::shared_ptr<const Generation> gen, const Policy& p,
                  int rows) {
  std::vector<std::unique_ptr<SyntheticFrame>> frames;
  std::mutex mu;
  std::condition_variable cv;
  int left = rows;
  Status first;
  for (int r = 0; r < rows; ++r) {
    auto f = std::make_unique<SyntheticFrame>();
    f->images.reserve(64);
    MakeFrame(p, uint64_t(r), f.get());
    PredictInput in;
    in.policy = p.name();
    in.robot_id = "";  // no robot: per-robot state (a gate's stream memory, /status) stays empty
    in.warmup = true;
    in.seed = uint64_t(r + 1);
    in.observations.assign(size_t(p.n_obs_steps()), f->obs);
    frames.push_back(std::move(f));
    batcher.SubmitOn(gen, std::move(in), Clock::now() + std::chrono::seconds(120), nullptr,
                     [&](const Status& s, PredictResult&&) {
                       std::lock_guard<std::mutex> lock(mu);
                       if (!s.ok() && first.ok()) first = s;
                       --left;
                       cv.notify_all();
                     });
  }
  std::unique_lock<std::mutex> lock(mu);
  cv.wait(lock, [&] { return left == 0; });
  return first;
}

}  // namespace

Status WarmUp(Batcher& batcher, std::shared_ptr<const Generation> gen, int max_batch,
              double* seconds) {
  const auto t0 = Clock::now();
  Status result;
  for (const auto& name : gen->Names()) {
    std::shared_ptr<Policy> p = gen->Find(name);
    for (int rows : {1, std::clamp(max_batch, 1, 8)}) {
      if (Status s = WarmPolicy(batcher, gen, *p, rows); !s.ok() && result.ok())
        result = Status(s.code(), "warm-up of policy '" + name + "': " + s.message());
    }
  }
  *seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return result;
}

}  // namespace omnid
