#include "omnid/sim/env.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <stdexcept>

#include "omnid/sim/seeding.h"

namespace omnid::sim {
namespace {

// MuJoCo's XML compiler keeps global state; compile one model at a time.
std::mutex& CompileMutex() {
  static std::mutex m;
  return m;
}

double Uniform(std::mt19937_64& rng, double lo, double hi) {
  return std::uniform_real_distribution<double>(lo, hi)(rng);
}

std::array<double, 4> YawQuat(double yaw) {
  return {std::cos(yaw / 2), 0, 0, std::sin(yaw / 2)};
}

std::array<double, 3> RandomUnit(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0, 1);
  std::array<double, 3> v{n(rng), n(rng), n(rng)};
  const double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) + 1e-12;
  for (double& c : v) c /= len;
  return v;
}

// Hue rotation and value scale of an RGB colour (HSV round trip).
void ShiftColour(float* rgb, double hue_shift_deg, double sat_scale, double val_scale) {
  const double r = rgb[0], g = rgb[1], b = rgb[2];
  const double mx = std::max({r, g, b}), mn = std::min({r, g, b}), c = mx - mn;
  double h = 0;
  if (c > 1e-9) {
    if (mx == r)
      h = std::fmod((g - b) / c + 6.0, 6.0);
    else if (mx == g)
      h = (b - r) / c + 2.0;
    else
      h = (r - g) / c + 4.0;
  }
  h = std::fmod(h * 60.0 + hue_shift_deg + 720.0, 360.0);
  const double s = std::clamp((mx > 0 ? c / mx : 0) * sat_scale, 0.0, 1.0);
  const double v = std::clamp(mx * val_scale, 0.0, 1.0);
  const double cc = v * s, hp = h / 60.0, xx = cc * (1 - std::fabs(std::fmod(hp, 2.0) - 1));
  double rr = 0, gg = 0, bb = 0;
  if (hp < 1) {
    rr = cc;
    gg = xx;
  } else if (hp < 2) {
    rr = xx;
    gg = cc;
  } else if (hp < 3) {
    gg = cc;
    bb = xx;
  } else if (hp < 4) {
    gg = xx;
    bb = cc;
  } else if (hp < 5) {
    rr = xx;
    bb = cc;
  } else {
    rr = cc;
    bb = xx;
  }
  const double m = v - cc;
  rgb[0] = static_cast<float>(rr + m);
  rgb[1] = static_cast<float>(gg + m);
  rgb[2] = static_cast<float>(bb + m);
}

// The dead-sensor variants: a camera whose depth sensor returns no valid pixel, or whose RGB sensor
// returns black (what a disconnected or covered camera sends).
void KillSensor(Variant variant, CameraView* view) {
  if (variant == Variant::kDeadDepth) std::fill(view->depth.begin(), view->depth.end(), 0.f);
  if (variant == Variant::kDeadRgb) {
    std::fill(view->rgb.begin(), view->rgb.end(), std::uint8_t{0});
    std::fill(view->mask.begin(), view->mask.end(), std::uint8_t{0});  // a detector sees black
  }
}

}  // namespace

// MuJoCo's default handlers append to MUJOCO_LOG.TXT in the working directory and wait for Enter
// on errors; report on stderr instead. Errors are fatal in MuJoCo (it cannot unwind).
static void InstallMujocoHandlers() {
  static std::once_flag once;
  std::call_once(once, [] {
    mju_user_error = [](const char* message) {
      std::fprintf(stderr, "omnid-sim: MuJoCo error: %s\n", message);
      std::exit(1);
    };
    mju_user_warning = [](const char* message) {
      std::fprintf(stderr, "omnid-sim: MuJoCo warning: %s\n", message);
    };
  });
}

SceneOptions SceneFor(const EnvConfig& config) {
  SceneOptions scene;
  scene.image_size_hint = std::max(config.image_width, config.image_height);
  for (const auto& [camera, side] : config.camera_sizes)
    scene.image_size_hint = std::max(scene.image_size_hint, side);
  scene.appearance_textures = config.randomize_appearance;
  scene.robot = config.robot;
  return scene;
}

std::unique_ptr<TabletopEnv> TabletopEnv::Create(const EnvConfig& config, std::string* error) {
  InstallMujocoHandlers();
  std::unique_ptr<TabletopEnv> env(new TabletopEnv(config));
  const std::string xml = BuildMjcf(config.task, config.variant, SceneFor(config));
  {
    std::lock_guard<std::mutex> lock(CompileMutex());
    mjVFS vfs;
    mj_defaultVFS(&vfs);
    const char* kName = "omnid_task.xml";
    mj_makeEmptyFileVFS(&vfs, kName, static_cast<int>(xml.size()));
    const int index = mj_findFileVFS(&vfs, kName);
    std::memcpy(vfs.filedata[index], xml.data(), xml.size());
    char err[1024] = {0};
    env->model_ = mj_loadXML(kName, &vfs, err, sizeof(err));
    mj_deleteVFS(&vfs);
    if (!env->model_) {
      *error = std::string("MJCF compile failed: ") + err;
      return nullptr;
    }
  }
  mjModel* m = env->model_;
  env->nominal_ = mj_copyModel(nullptr, m);
  env->data_ = mj_makeData(m);
  auto id = [&](int type, const std::string& name) {
    const int i = mj_name2id(m, type, name.c_str());
    if (i < 0) *error = "model lacks " + name;
    return i;
  };
  if (config.robot == Robot::kArm) {
    env->arm_ = ArmController::Create(m, error);
    if (!env->arm_) return nullptr;
  } else {
    env->jnt_gx_ = id(mjOBJ_JOINT, "gx");
    env->act_x_ = id(mjOBJ_ACTUATOR, "ax");
  }
  env->jnt_fl_ = id(mjOBJ_JOINT, "fl");
  env->jnt_fr_ = id(mjOBJ_JOINT, "fr");
  env->act_fl_ = id(mjOBJ_ACTUATOR, "afl");
  env->act_fr_ = id(mjOBJ_ACTUATOR, "afr");
  env->site_grip_ = id(mjOBJ_SITE, "grip");
  env->body_finger_l_ = id(mjOBJ_BODY, "finger_left");
  env->body_finger_r_ = id(mjOBJ_BODY, "finger_right");
  env->body_table_ = id(mjOBJ_BODY, "table");
  for (const auto& o : TaskObjects(config.task)) env->object_bodies_.push_back(id(mjOBJ_BODY, o));
  if (config.variant == Variant::kDistractors)
    for (int i = 0; i < kNumDistractors; ++i)
      env->distractor_bodies_.push_back(id(mjOBJ_BODY, "distractor" + std::to_string(i)));
  if (config.task == TaskKind::kPush) env->target_geom_ = id(mjOBJ_GEOM, "target");
  for (const auto& c : config.cameras) env->camera_ids_.push_back(id(mjOBJ_CAMERA, c));
  if (!error->empty()) return nullptr;
  env->body_labels_.assign(static_cast<size_t>(m->nbody), 0);
  for (size_t i = 0; i < env->object_bodies_.size(); ++i)
    env->body_labels_[static_cast<size_t>(env->object_bodies_[i])] =
        static_cast<std::uint8_t>(i + 1);
  env->Reset(0);
  return env;
}

TabletopEnv::~TabletopEnv() {
  renderers_.clear();
  if (data_) mj_deleteData(data_);
  if (model_) mj_deleteModel(model_);
  if (nominal_) mj_deleteModel(nominal_);
}

void TabletopEnv::Reset(std::uint64_t seed) {
  seed_ = seed;
  step_ = 0;
  mj_copyModel(model_, nominal_);  // variants start from the nominal model every episode
  mj_resetData(model_, data_);
  std::mt19937_64 layout(SeedFor(seed, SeedStream::kLayout));
  std::mt19937_64 look(SeedFor(seed, SeedStream::kVariant));
  noise_rng_.assign(camera_ids_.size(), std::mt19937_64());
  for (size_t c = 0; c < noise_rng_.size(); ++c)
    noise_rng_[c].seed(SeedFor(seed, SeedStream::kSensorNoise) + 0x9E3779B97F4A7C15ull * c);
  mask_rng_.assign(camera_ids_.size(), std::mt19937_64());
  for (size_t c = 0; c < mask_rng_.size(); ++c)
    mask_rng_[c].seed(SeedFor(seed, SeedStream::kMaskNoise) + 0x9E3779B97F4A7C15ull * c);
  PlaceObjects(layout);
  if (config_.randomize_appearance) {
    std::mt19937_64 appearance(SeedFor(seed, SeedStream::kAppearance));
    RandomizeAppearance(appearance);
  }
  ApplyVariant(look);
  mj_forward(model_, data_);
}

void TabletopEnv::PlaceObjects(std::mt19937_64& rng) {
  const double pi = M_PI;
  auto place = [&](int body, double x, double y, double yaw, double half = kCubeHalf) {
    const int adr = model_->jnt_qposadr[model_->body_jntadr[body]];
    mjtNum* q = data_->qpos + adr;
    q[0] = x;
    q[1] = y;
    q[2] = half;
    const auto quat = YawQuat(yaw);
    std::copy(quat.begin(), quat.end(), q + 3);
  };
  const auto yaw = [&] { return Uniform(rng, -pi / 12, pi / 12); };
  switch (config_.task) {
    case TaskKind::kLift: {
      const double x = Uniform(rng, -0.1, 0.1), y = Uniform(rng, -0.1, 0.1);
      place(object_bodies_[0], x, y, yaw());
      break;
    }
    case TaskKind::kStack: {
      double x0, y0, x1, y1;
      do {
        x0 = Uniform(rng, -0.1, 0.1);
        y0 = Uniform(rng, -0.1, 0.1);
        x1 = Uniform(rng, -0.1, 0.1);
        y1 = Uniform(rng, -0.1, 0.1);
      } while (std::hypot(x0 - x1, y0 - y1) < 0.1);
      place(object_bodies_[0], x0, y0, yaw());
      place(object_bodies_[1], x1, y1, yaw(), kBaseHalf);
      break;
    }
    case TaskKind::kPush: {
      double x, y, tx, ty;
      do {
        x = Uniform(rng, -0.1, 0.1);
        y = Uniform(rng, -0.1, 0.1);
        const double angle = Uniform(rng, -pi, pi), dist = Uniform(rng, 0.08, 0.14);
        tx = x + dist * std::cos(angle);
        ty = y + dist * std::sin(angle);
      } while (std::fabs(tx) > 0.14 || std::fabs(ty) > 0.14);
      place(object_bodies_[0], x, y, yaw());
      push_target_ = {tx, ty};
      const int mocap = model_->body_mocapid[mj_name2id(model_, mjOBJ_BODY, "target")];
      data_->mocap_pos[3 * mocap + 0] = tx;
      data_->mocap_pos[3 * mocap + 1] = ty;
      break;
    }
  }
  // Gripper starts open, hovering near the centre.
  SetGripper({Uniform(rng, -0.03, 0.03), Uniform(rng, -0.03, 0.03), Uniform(rng, 0.2, 0.24)},
             2 * kFingerTravel);
}

void TabletopEnv::ApplyVariant(std::mt19937_64& rng) {
  mjModel* m = model_;
  switch (config_.variant) {
    case Variant::kNominal:
    case Variant::kDepthNoise:  // applied to images in Observe
    case Variant::kDeadDepth:
    case Variant::kDeadRgb:
    case Variant::kMaskNoise: break;  // applied to masks in Observe
    case Variant::kBackground: {
      const int table_geom = mj_name2id(m, mjOBJ_GEOM, "table");
      const int floor_geom = mj_name2id(m, mjOBJ_GEOM, "floor");
      const auto pick = [&](int geom, const std::string& prefix) {
        const int k = std::uniform_int_distribution<int>(0, 3)(rng);
        const int mat = mj_name2id(m, mjOBJ_MATERIAL, (prefix + std::to_string(k)).c_str());
        m->geom_matid[geom] = mat;
        for (int c = 0; c < 3; ++c)
          m->mat_rgba[4 * mat + c] = static_cast<float>(Uniform(rng, 0.55, 1.0));
      };
      pick(table_geom, "table_alt");
      pick(floor_geom, "floor_alt");
      break;
    }
    case Variant::kLighting: {
      const int key = mj_name2id(m, mjOBJ_LIGHT, "key");
      const int fill = mj_name2id(m, mjOBJ_LIGHT, "fill");
      const double azimuth = Uniform(rng, -M_PI, M_PI), elevation = Uniform(rng, 0.75, 1.45);
      const double dir[3] = {-std::cos(elevation) * std::cos(azimuth),
                             -std::cos(elevation) * std::sin(azimuth), -std::sin(elevation)};
      for (int c = 0; c < 3; ++c) {
        m->light_dir[3 * key + c] = m->light_dir0[3 * key + c] = dir[c];
        m->light_pos[3 * key + c] = m->light_pos0[3 * key + c] = -1.7 * dir[c];
      }
      const double intensity = Uniform(rng, 0.2, 1.0);
      for (int c = 0; c < 3; ++c) {
        m->light_diffuse[3 * key + c] = static_cast<float>(intensity * Uniform(rng, 0.7, 1.2));
        m->light_diffuse[3 * fill + c] = static_cast<float>(Uniform(rng, 0.0, 0.4));
      }
      const float ambient = static_cast<float>(Uniform(rng, 0.05, 0.45));
      const float diffuse = static_cast<float>(Uniform(rng, 0.1, 0.5));
      for (int c = 0; c < 3; ++c) {
        m->vis.headlight.ambient[c] = ambient;
        m->vis.headlight.diffuse[c] = diffuse;
      }
      break;
    }
    case Variant::kCameraShift: {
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
      break;
    }
    case Variant::kDistractors: {
      std::vector<std::array<double, 2>> taken;
      for (int b : object_bodies_) {
        const int adr = m->jnt_qposadr[m->body_jntadr[b]];
        taken.push_back({data_->qpos[adr], data_->qpos[adr + 1]});
      }
      if (config_.task == TaskKind::kPush) taken.push_back(push_target_);
      const size_t n_task = taken.size();
      for (int b : distractor_bodies_) {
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
        data_->qpos[adr] = x;
        data_->qpos[adr + 1] = y;
        data_->qpos[adr + 2] = zrest + 0.001;
        const auto quat = YawQuat(Uniform(rng, -M_PI, M_PI));
        std::copy(quat.begin(), quat.end(), data_->qpos + adr + 3);
        float* rgba = m->geom_rgba + 4 * geom;
        ShiftColour(rgba, Uniform(rng, -180, 180), Uniform(rng, 0.7, 1.2), Uniform(rng, 0.7, 1.2));
      }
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
  const int key = mj_name2id(m, mjOBJ_LIGHT, "key");
  const int fill = mj_name2id(m, mjOBJ_LIGHT, "fill");
  const double azimuth = Uniform(rng, -M_PI, M_PI), elevation = Uniform(rng, 0.7, 1.5);
  const double dir[3] = {-std::cos(elevation) * std::cos(azimuth),
                         -std::cos(elevation) * std::sin(azimuth), -std::sin(elevation)};
  for (int c = 0; c < 3; ++c) {
    m->light_dir[3 * key + c] = m->light_dir0[3 * key + c] = dir[c];
    m->light_pos[3 * key + c] = m->light_pos0[3 * key + c] = -1.7 * dir[c];
  }
  const double intensity = Uniform(rng, 0.3, 1.0);
  for (int c = 0; c < 3; ++c) {
    m->light_diffuse[3 * key + c] = static_cast<float>(intensity * Uniform(rng, 0.75, 1.15));
    m->light_diffuse[3 * fill + c] = static_cast<float>(Uniform(rng, 0.0, 0.4));
  }
  const float ambient = static_cast<float>(Uniform(rng, 0.1, 0.45));
  const float diffuse = static_cast<float>(Uniform(rng, 0.15, 0.5));
  for (int c = 0; c < 3; ++c) {
    m->vis.headlight.ambient[c] = ambient;
    m->vis.headlight.diffuse[c] = diffuse;
  }
  // Task objects: a hue turn of up to 80 degrees either way, saturation and value scaled.
  for (int b : object_bodies_)
    ShiftColour(m->geom_rgba + 4 * m->body_geomadr[b], Uniform(rng, -80, 80),
                Uniform(rng, 0.55, 1.1), Uniform(rng, 0.55, 1.2));
}

void TabletopEnv::Step(const Action& action) {
  const double x = std::clamp<double>(action[0], -0.25, 0.25);
  const double y = std::clamp<double>(action[1], -0.25, 0.25);
  const double z = std::clamp<double>(action[2], 0.0, 0.4);
  const double g = std::isfinite(action[3]) ? std::clamp<double>(action[3], -1, 1) : -1.0;
  const double finger = kFingerTravel * (1.0 - g) / 2.0;
  data_->ctrl[act_fl_] = finger;
  data_->ctrl[act_fr_] = finger;
  if (arm_) {  // the Cartesian controller: IK of the grip point, rate-limited joint targets
    if (std::isfinite(x) && std::isfinite(y) && std::isfinite(z)) arm_target_ = {x, y, z};
    // The joint targets ramp from where the joints are to the step's goal over the substeps, so
    // that the servos follow a trajectory instead of a jump (a jump saturates their torques).
    const std::array<double, 7> start = arm_->Joints(data_);
    std::array<double, 7> goal, q;
    arm_->Command(data_, arm_target_, kControlDt, &goal);
    for (int i = 0; i < kSubsteps; ++i) {
      const double s = double(i + 1) / kSubsteps;
      for (int j = 0; j < 7; ++j)
        q[size_t(j)] = start[size_t(j)] + s * (goal[size_t(j)] - start[size_t(j)]);
      arm_->Drive(data_, q);
      arm_->Compensate(data_);
      mj_step(model_, data_);
    }
    ++step_;
    return;
  }
  data_->ctrl[act_x_ + 0] = std::isfinite(x) ? x : data_->ctrl[act_x_ + 0];
  data_->ctrl[act_x_ + 1] = std::isfinite(y) ? y : data_->ctrl[act_x_ + 1];
  data_->ctrl[act_x_ + 2] = std::isfinite(z) ? z : data_->ctrl[act_x_ + 2];
  for (int i = 0; i < kSubsteps; ++i) mj_step(model_, data_);
  ++step_;
}

ObservationFrame TabletopEnv::Observe(bool with_images, const std::vector<std::string>& cameras) {
  ObservationFrame f;
  f.step = step_;
  f.time = data_->time;
  for (int c = 0; c < 3; ++c)
    f.eef_pos[c] = static_cast<float>(data_->site_xpos[3 * site_grip_ + c]);
  f.gripper = static_cast<float>(data_->qpos[model_->jnt_qposadr[jnt_fl_]] +
                                 data_->qpos[model_->jnt_qposadr[jnt_fr_]]);
  if (arm_) {
    for (double q : arm_->Joints(data_)) f.joint_pos.push_back(static_cast<float>(q));
    for (double v : arm_->Velocities(data_)) f.joint_vel.push_back(static_cast<float>(v));
    mjtNum quat[4];
    mju_mat2Quat(quat, data_->site_xmat + 9 * site_grip_);
    for (int c = 0; c < 4; ++c) f.eef_quat[size_t(c)] = static_cast<float>(quat[c]);
    f.finger_qpos = {static_cast<float>(data_->qpos[model_->jnt_qposadr[jnt_fl_]]),
                     static_cast<float>(data_->qpos[model_->jnt_qposadr[jnt_fr_]])};
  }
  const auto names = TaskObjects(config_.task);
  for (size_t i = 0; i < names.size(); ++i) {
    ObjectPose p;
    p.name = names[i];
    const int b = object_bodies_[i];
    for (int c = 0; c < 3; ++c) p.pos[c] = data_->xpos[3 * b + c];
    for (int c = 0; c < 4; ++c) p.quat[c] = data_->xquat[4 * b + c];
    f.objects.push_back(p);
  }
  if (config_.task == TaskKind::kPush) {
    ObjectPose t;
    t.name = "target";
    t.pos = {push_target_[0], push_target_[1], 0.0};
    f.objects.push_back(t);
  }
  if (with_images) {
    for (size_t c = 0; c < camera_ids_.size(); ++c) {
      if (!Selected(cameras, c)) continue;
      OffscreenRenderer& renderer = RendererFor(config_.CameraSize(config_.cameras[c]));
      CameraView v;
      renderer.Render(model_, data_, camera_ids_[c], &v);
      if (config_.variant == Variant::kDepthNoise) ApplyDepthNoise(&v, noise_rng_[c]);
      if (config_.masks) {
        renderer.RenderMask(model_, data_, camera_ids_[c], body_labels_, &v);
        if (config_.variant == Variant::kMaskNoise) ApplyMaskNoise(&v, mask_rng_[c]);
      }
      if (std::find(config_.dead_cameras.begin(), config_.dead_cameras.end(), config_.cameras[c]) !=
          config_.dead_cameras.end())
        KillSensor(config_.variant, &v);
      f.views.push_back(std::move(v));
    }
  }
  return f;
}

OffscreenRenderer& TabletopEnv::RendererFor(std::pair<int, int> size) {
  auto& r = renderers_[size];
  if (!r) {
    std::string error;
    r = OffscreenRenderer::Create(model_, size.first, size.second, &error);
    if (!r) {
      renderers_.erase(size);
      throw std::runtime_error("renderer: " + error);
    }
  }
  return *r;
}

bool TabletopEnv::Selected(const std::vector<std::string>& cameras, size_t c) const {
  return cameras.empty() ||
         std::find(cameras.begin(), cameras.end(), config_.cameras[c]) != cameras.end();
}

void TabletopEnv::SkipImages(const std::vector<std::string>& cameras) {
  // The per-frame randomness: depth noise and mask noise. Their draws do not depend on the
  // pixels, so the same draws on a blank frame of the camera's size leave each stream where
  // rendering would.
  const bool depth_noise = config_.variant == Variant::kDepthNoise;
  const bool mask_noise = config_.masks && config_.variant == Variant::kMaskNoise;
  if (!depth_noise && !mask_noise) return;
  for (size_t c = 0; c < camera_ids_.size(); ++c) {
    if (!Selected(cameras, c)) continue;
    const auto [w, h] = config_.CameraSize(config_.cameras[c]);
    const size_t pixels = static_cast<size_t>(w) * static_cast<size_t>(h);
    CameraView blank;
    blank.intrinsics.width = w;
    blank.intrinsics.height = h;
    blank.depth.assign(depth_noise ? pixels : 0, 0.f);
    blank.mask.assign(mask_noise ? pixels : 0, 0);
    if (depth_noise) ApplyDepthNoise(&blank, noise_rng_[c]);
    if (mask_noise) ApplyMaskNoise(&blank, mask_rng_[c]);
  }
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

bool TabletopEnv::InContact(int body_a, int body_b) const {
  for (int i = 0; i < data_->ncon; ++i) {
    const int b1 = model_->geom_bodyid[data_->contact[i].geom1];
    const int b2 = model_->geom_bodyid[data_->contact[i].geom2];
    if ((b1 == body_a && b2 == body_b) || (b1 == body_b && b2 == body_a)) return true;
  }
  return false;
}

std::array<double, 3> TabletopEnv::BodyPos(int body) const {
  return {data_->xpos[3 * body], data_->xpos[3 * body + 1], data_->xpos[3 * body + 2]};
}

bool TabletopEnv::Success() const {
  switch (config_.task) {
    case TaskKind::kLift: {
      // The cube's bottom face is at least 4 cm above the table top (z = 0).
      return BodyPos(object_bodies_[0])[2] - kCubeHalf >= 0.04;
    }
    case TaskKind::kStack: {
      const auto red = BodyPos(object_bodies_[0]);
      const auto blue = BodyPos(object_bodies_[1]);
      const double dz = red[2] - blue[2];
      const bool on_top = std::fabs(dz - (kCubeHalf + kBaseHalf)) < 0.005 &&
                          std::hypot(red[0] - blue[0], red[1] - blue[1]) < kCubeHalf;
      const bool touching = InContact(object_bodies_[0], object_bodies_[1]);
      const bool released = !InContact(object_bodies_[0], body_finger_l_) &&
                            !InContact(object_bodies_[0], body_finger_r_);
      return on_top && touching && released;
    }
    case TaskKind::kPush: {
      const auto cube = BodyPos(object_bodies_[0]);
      return std::hypot(cube[0] - push_target_[0], cube[1] - push_target_[1]) < kPushTargetRadius &&
             cube[2] < kCubeHalf + 0.005;
    }
  }
  return false;
}

bool TabletopEnv::SubgoalReached() const {
  const int object = object_bodies_[0];
  const bool left = InContact(object, body_finger_l_), right = InContact(object, body_finger_r_);
  switch (config_.task) {
    case TaskKind::kLift: return left && right;
    case TaskKind::kStack: return (left || right) && BodyPos(object)[2] - kCubeHalf >= 0.02;
    case TaskKind::kPush: return left || right;
  }
  return false;
}

std::vector<double> TabletopEnv::State() const {
  std::vector<double> s;
  s.reserve(1 + model_->nq + model_->nv);
  s.push_back(data_->time);
  s.insert(s.end(), data_->qpos, data_->qpos + model_->nq);
  s.insert(s.end(), data_->qvel, data_->qvel + model_->nv);
  return s;
}

void TabletopEnv::SetObjectPose(const std::string& object, const std::array<double, 3>& pos,
                                const std::array<double, 4>& quat) {
  const int body = mj_name2id(model_, mjOBJ_BODY, object.c_str());
  if (body < 0 || model_->body_jntnum[body] != 1)
    throw std::invalid_argument("no free object " + object);
  const int jnt = model_->body_jntadr[body];
  std::copy(pos.begin(), pos.end(), data_->qpos + model_->jnt_qposadr[jnt]);
  std::copy(quat.begin(), quat.end(), data_->qpos + model_->jnt_qposadr[jnt] + 3);
  std::fill_n(data_->qvel + model_->jnt_dofadr[jnt], 6, 0.0);
}

void TabletopEnv::SetGripper(const std::array<double, 3>& pos, double opening) {
  const double finger = std::clamp(opening / 2, 0.0, kFingerTravel);
  if (arm_) {
    std::array<double, 7> q = kArmRest;
    arm_->Solve(pos, &q);
    arm_->Place(data_, q);
    arm_target_ = pos;
    data_->qpos[model_->jnt_qposadr[jnt_fl_]] = finger;
    data_->qpos[model_->jnt_qposadr[jnt_fr_]] = finger;
    data_->ctrl[act_fl_] = finger;
    data_->ctrl[act_fr_] = finger;
    mj_forward(model_, data_);
    return;
  }
  const int adr = model_->jnt_qposadr[jnt_gx_];  // gx, gy, gz, fl, fr are consecutive
  for (int c = 0; c < 3; ++c) {
    data_->qpos[adr + c] = pos[c];
    data_->ctrl[act_x_ + c] = pos[c];
  }
  data_->qpos[model_->jnt_qposadr[jnt_fl_]] = finger;
  data_->qpos[model_->jnt_qposadr[jnt_fr_]] = finger;
  data_->ctrl[act_fl_] = finger;
  data_->ctrl[act_fr_] = finger;
  std::fill_n(data_->qvel + model_->jnt_dofadr[jnt_gx_], 3, 0.0);
}

void TabletopEnv::Forward() {
  mj_forward(model_, data_);
}

void TabletopEnv::Settle(double seconds) {
  const int n = static_cast<int>(seconds / model_->opt.timestep);
  for (int i = 0; i < n; ++i) {
    if (arm_) arm_->Compensate(data_);
    mj_step(model_, data_);
  }
}

}  // namespace omnid::sim
