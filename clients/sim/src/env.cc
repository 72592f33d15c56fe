#include "omnid/sim/env.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <stdexcept>

#include "env_random.h"
#include "omnid/sim/seeding.h"

namespace omnid::sim {
namespace {

using detail::RandomUnit;
using detail::ShiftColour;
using detail::Uniform;
using detail::YawQuat;

// MuJoCo's XML compiler keeps global state; compile one model at a time.
std::mutex& CompileMutex() {
  static std::mutex m;
  return m;
}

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
