// The environment's appearance and layout variants (Variant), its domain randomization
// (--randomize appearance) and the sensor-noise variants applied to rendered views.
#include <algorithm>
#include <cmath>
#include <random>

#include "env_random.h"
#include "omnid/sim/env.h"

namespace omnid::sim {
namespace {

using detail::RandomUnit;
using detail::ShiftColour;
using detail::Uniform;
using detail::YawQuat;

// The ranges the key light, the fill and the headlight are drawn from.
struct LightRanges {
  double elevation_lo, elevation_hi, intensity_lo, key_scale_lo, key_scale_hi, ambient_lo,
      ambient_hi, diffuse_lo, diffuse_hi;
};

void RandomLights(mjModel* m, std::mt19937_64& rng, const LightRanges& r) {
  const int key = mj_name2id(m, mjOBJ_LIGHT, "key");
  const int fill = mj_name2id(m, mjOBJ_LIGHT, "fill");
  const double azimuth = Uniform(rng, -M_PI, M_PI);
  const double elevation = Uniform(rng, r.elevation_lo, r.elevation_hi);
  const double dir[3] = {-std::cos(elevation) * std::cos(azimuth),
                         -std::cos(elevation) * std::sin(azimuth), -std::sin(elevation)};
  for (int c = 0; c < 3; ++c) {
    m->light_dir[3 * key + c] = m->light_dir0[3 * key + c] = dir[c];
    m->light_pos[3 * key + c] = m->light_pos0[3 * key + c] = -1.7 * dir[c];
  }
  const double intensity = Uniform(rng, r.intensity_lo, 1.0);
  for (int c = 0; c < 3; ++c) {
    m->light_diffuse[3 * key + c] =
        static_cast<float>(intensity * Uniform(rng, r.key_scale_lo, r.key_scale_hi));
    m->light_diffuse[3 * fill + c] = static_cast<float>(Uniform(rng, 0.0, 0.4));
  }
  const float ambient = static_cast<float>(Uniform(rng, r.ambient_lo, r.ambient_hi));
  const float diffuse = static_cast<float>(Uniform(rng, r.diffuse_lo, r.diffuse_hi));
  for (int c = 0; c < 3; ++c) {
    m->vis.headlight.ambient[c] = ambient;
    m->vis.headlight.diffuse[c] = diffuse;
  }
}

// Table and floor from the background variant's own materials, in a random light colour.
void Background(mjModel* m, std::mt19937_64& rng) {
  const auto pick = [&](int geom, const std::string& prefix) {
    const int k = std::uniform_int_distribution<int>(0, 3)(rng);
    const int mat = mj_name2id(m, mjOBJ_MATERIAL, (prefix + std::to_string(k)).c_str());
    m->geom_matid[geom] = mat;
    for (int c = 0; c < 3; ++c)
      m->mat_rgba[4 * mat + c] = static_cast<float>(Uniform(rng, 0.55, 1.0));
  };
  pick(mj_name2id(m, mjOBJ_GEOM, "table"), "table_alt");
  pick(mj_name2id(m, mjOBJ_GEOM, "floor"), "floor_alt");
}

// Every camera moved by a few centimetres (the wrist's by millimetres) and turned a few degrees.
void CameraShift(mjModel* m, std::mt19937_64& rng) {
  for (int cam = 0; cam < m->ncam; ++cam) {
    const bool wrist = std::string(mj_id2name(m, mjOBJ_CAMERA, cam)) == "wrist";
    const double shift = wrist ? Uniform(rng, 0.005, 0.01) : Uniform(rng, 0.01, 0.03);
    const double angle = (wrist ? Uniform(rng, 1.0, 2.0) : Uniform(rng, 1.5, 4.0)) * M_PI / 180;
    const auto dp = RandomUnit(rng);
    const auto axis = RandomUnit(rng);
    for (int c = 0; c < 3; ++c) m->cam_pos[3 * cam + c] += shift * dp[c];
    const mjtNum dq[4] = {std::cos(angle / 2), std::sin(angle / 2) * axis[0],
                          std::sin(angle / 2) * axis[1], std::sin(angle / 2) * axis[2]};
    mjtNum q[4];
    mju_mulQuat(q, m->cam_quat + 4 * cam, dq);
    mju_normalize4(q);
    std::copy(q, q + 4, m->cam_quat + 4 * cam);
  }
}

// Places each distractor body on the table, clear of the task's objects (`taken`, the first
// `n_task` of them) and of each other, with a random yaw and colour.
void Distractors(mjModel* m, mjData* d, const std::vector<int>& bodies,
                 std::vector<std::array<double, 2>> taken, std::mt19937_64& rng) {
  const size_t n_task = taken.size();
  for (int b : bodies) {
    double x = 0, y = 0;
    for (int attempt = 0; attempt < 200; ++attempt) {
      x = Uniform(rng, -0.2, 0.2);
      y = Uniform(rng, -0.2, 0.2);
      bool ok = true;
      for (size_t i = 0; i < taken.size(); ++i)
        ok = ok && std::hypot(x - taken[i][0], y - taken[i][1]) >= (i < n_task ? 0.1 : 0.06);
      if (ok) break;
    }
    taken.push_back({x, y});
    const int adr = m->jnt_qposadr[m->body_jntadr[b]];
    const int geom = m->body_geomadr[b];
    // Resting height: the geom's half extent along world z (the capsule lies on its side).
    const mjtNum* size = m->geom_size + 3 * geom;
    double zrest = size[2];
    if (m->geom_type[geom] == mjGEOM_SPHERE || m->geom_type[geom] == mjGEOM_CAPSULE)
      zrest = size[0];
    if (m->geom_type[geom] == mjGEOM_CYLINDER) zrest = size[1];
    d->qpos[adr] = x;
    d->qpos[adr + 1] = y;
    d->qpos[adr + 2] = zrest + 0.001;
    const auto quat = YawQuat(Uniform(rng, -M_PI, M_PI));
    std::copy(quat.begin(), quat.end(), d->qpos + adr + 3);
    float* rgba = m->geom_rgba + 4 * geom;
    ShiftColour(rgba, Uniform(rng, -180, 180), Uniform(rng, 0.7, 1.2), Uniform(rng, 0.7, 1.2));
  }
}

}  // namespace

void TabletopEnv::ApplyVariant(std::mt19937_64& rng) {
  mjModel* m = model_;
  switch (config_.variant) {
    case Variant::kNominal:
    case Variant::kDepthNoise:  // applied to images in Observe
    case Variant::kDeadDepth:
    case Variant::kDeadRgb:
    case Variant::kMaskNoise: break;  // applied to masks in Observe
    case Variant::kBackground: Background(m, rng); break;
    case Variant::kLighting:
      RandomLights(m, rng, {0.75, 1.45, 0.2, 0.7, 1.2, 0.05, 0.45, 0.1, 0.5});
      break;
    case Variant::kCameraShift: CameraShift(m, rng); break;
    case Variant::kDistractors: {
      std::vector<std::array<double, 2>> taken;
      for (int b : object_bodies_) {
        const int adr = m->jnt_qposadr[m->body_jntadr[b]];
        taken.push_back({data_->qpos[adr], data_->qpos[adr + 1]});
      }
      if (config_.task == TaskKind::kPush) taken.push_back(push_target_);
      Distractors(m, data_, distractor_bodies_, std::move(taken), rng);
      break;
    }
    case Variant::kObjectColor: {
      for (int b : object_bodies_) {
        const int geom = m->body_geomadr[b];
        const double sign = std::uniform_int_distribution<int>(0, 1)(rng) ? 1.0 : -1.0;
        ShiftColour(m->geom_rgba + 4 * geom, sign * Uniform(rng, 25, 70), Uniform(rng, 0.6, 1.0),
                    Uniform(rng, 0.6, 1.15));
      }
      break;
    }
  }
}

void TabletopEnv::RandomizeAppearance(std::mt19937_64& rng) {
  mjModel* m = model_;
  // Table and floor: the nominal material or one of randomization's own, in a random colour.
  for (const char* name : {"table", "floor"}) {
    const int geom = mj_name2id(m, mjOBJ_GEOM, name);
    const int k = std::uniform_int_distribution<int>(-1, 3)(rng);
    const int mat = k < 0 ? m->geom_matid[geom]
                          : mj_name2id(m, mjOBJ_MATERIAL,
                                       (std::string(name) + "_rand" + std::to_string(k)).c_str());
    m->geom_matid[geom] = mat;
    if (mat >= 0)
      for (int c = 0; c < 3; ++c)
        m->mat_rgba[4 * mat + c] = static_cast<float>(Uniform(rng, 0.35, 1.0));
  }
  // Lights: the key light's direction and strength, the fill and the headlight.
  RandomLights(m, rng, {0.7, 1.5, 0.3, 0.75, 1.15, 0.1, 0.45, 0.15, 0.5});
  // Task objects: a hue turn of up to 80 degrees either way, saturation and value scaled.
  for (int b : object_bodies_)
    ShiftColour(m->geom_rgba + 4 * m->body_geomadr[b], Uniform(rng, -80, 80),
                Uniform(rng, 0.55, 1.1), Uniform(rng, 0.55, 1.2));
}

void TabletopEnv::ApplyMaskNoise(CameraView* view, std::mt19937_64& rng) const {
  // A detector's failures, per frame and object: a miss (15 %), a box-like shift of up to 8 % of
  // the image (every frame), and under-segmentation, an erosion by 1-2 pixels (half the frames).
  const int w = view->intrinsics.width, h = view->intrinsics.height;
  const int max_shift = std::max(1, static_cast<int>(std::lround(0.08 * std::max(w, h))));
  std::vector<std::uint8_t> out(view->mask.size(), 0);
  const size_t n_objects = object_bodies_.size();
  for (size_t o = 0; o < n_objects; ++o) {
    const auto label = static_cast<std::uint8_t>(o + 1);
    const bool dropped = Uniform(rng, 0, 1) < 0.15;
    const int dx = static_cast<int>(std::lround(Uniform(rng, -max_shift, max_shift)));
    const int dy = static_cast<int>(std::lround(Uniform(rng, -max_shift, max_shift)));
    const double erode_draw = Uniform(rng, 0, 1);
    const int erode = erode_draw < 0.25 ? 1 : erode_draw < 0.5 ? 2 : 0;
    if (dropped) continue;
    auto at = [&](int x, int y) {
      return x >= 0 && y >= 0 && x < w && y < h &&
             view->mask[static_cast<size_t>(y) * w + x] == label;
    };
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        if (!at(x, y)) continue;
        bool keep = true;  // eroded: every pixel within `erode` (Chebyshev) is the object too
        for (int ey = -erode; ey <= erode && keep; ++ey)
          for (int ex = -erode; ex <= erode && keep; ++ex) keep = at(x + ex, y + ey);
        const int tx = x + dx, ty = y + dy;
        if (keep && tx >= 0 && ty >= 0 && tx < w && ty < h)
          out[static_cast<size_t>(ty) * w + tx] = label;
      }
  }
  view->mask = std::move(out);
}

void TabletopEnv::ApplyDepthNoise(CameraView* view, std::mt19937_64& rng) {
  // Structured-light style: noise grows with distance squared; readings vanish at depth edges
  // (more often) and at random pixels. A missing reading is 0.
  const int w = view->intrinsics.width, h = view->intrinsics.height;
  std::vector<float>& d = view->depth;
  const std::vector<float> clean = d;
  std::normal_distribution<float> gauss(0.f, 1.f);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      const float z = clean[r * w + c];
      float edge = 0.f;
      if (r > 0) edge = std::max(edge, std::fabs(z - clean[(r - 1) * w + c]));
      if (r + 1 < h) edge = std::max(edge, std::fabs(z - clean[(r + 1) * w + c]));
      if (c > 0) edge = std::max(edge, std::fabs(z - clean[r * w + c - 1]));
      if (c + 1 < w) edge = std::max(edge, std::fabs(z - clean[r * w + c + 1]));
      const float sigma = 0.001f + 0.004f * z * z;
      const float noisy = z + sigma * gauss(rng);
      const float drop = u(rng);
      const bool dropped = drop < 0.02f || (edge > 0.02f && drop < 0.6f);
      d[r * w + c] = dropped ? 0.f : noisy;
    }
  }
}

}  // namespace omnid::sim
