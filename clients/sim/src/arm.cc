#include "omnid/sim/arm.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "omnid/sim/task.h"

namespace omnid::sim {
namespace {

using K = PandaKinematics;

// The PD servo and force limit of each joint (the shoulder joints carry the most). The damping
// is the joint's own (MuJoCo integrates joint damping implicitly, so these gains are stable at the
// 2 ms step; as an actuator's velocity bias they are not).
constexpr std::array<double, 7> kKp = {4500, 4500, 3500, 3500, 600, 600, 300};
constexpr std::array<double, 7> kKv = {150, 150, 120, 120, 15, 15, 8};
constexpr std::array<double, 7> kForce = {87, 87, 87, 87, 12, 12, 12};
constexpr std::array<double, 8> kMass = {4.97, 0.65, 3.23, 3.59, 1.23, 1.67, 0.74, 0.73};

std::string Quat(double alpha) {
  char buf[96];
  std::snprintf(buf, sizeof(buf), "%.9f %.9f 0 0", std::cos(alpha / 2), std::sin(alpha / 2));
  return buf;
}

// Link i+1's pose in link i (modified DH): RotX(alpha) TransX(a), then TransZ(d) along the
// joint axis.
std::string LinkPose(int i) {
  char buf[160];
  std::snprintf(buf, sizeof(buf), R"(pos="%.6f %.6f %.6f" quat="%s")", K::a[size_t(i)],
                -std::sin(K::alpha[size_t(i)]) * K::d[size_t(i)],
                std::cos(K::alpha[size_t(i)]) * K::d[size_t(i)], Quat(K::alpha[size_t(i)]).c_str());
  return buf;
}

std::string Capsule(const char* from_to, double radius, double mass) {
  char buf[200];
  std::snprintf(buf, sizeof(buf),
                R"(<geom class="arm" type="capsule" fromto="%s" size="%.3f" mass="%.3f"/>)",
                from_to, radius, mass);
  return buf;
}

// The link geometry between joint frames, in each link's own frame.
const char* kLinkGeoms[7][2] = {
    {"0 0 -0.26 0 0 -0.05", "0 0 -0.05 0 0 0.04"},     // link1: the column
    {"0 0 -0.05 0 0 0.05", "0 0 0 0 -0.1 0"},          // link2: the shoulder
    {"0 0 -0.29 0 0 -0.03", "0 0 -0.03 0.08 0 0"},     // link3: the upper arm
    {"0 0 -0.05 0 0 0.05", "0 0 0 -0.06 0.12 0"},      // link4: the elbow
    {"0.07 0 -0.33 0 0 -0.05", "0 0 -0.05 0 0 0.03"},  // link5: the forearm
    {"0 0 -0.04 0 0 0.04", "0 0 0 0.088 0 0"},         // link6: the wrist
    {"0 0 -0.04 0 0 0.04", "0 0 0.04 0 0 0.09"}};      // link7: to the flange
constexpr double kLinkRadius[7] = {0.06, 0.06, 0.055, 0.055, 0.05, 0.045, 0.04};

void Matmul4(const std::array<double, 16>& a, const std::array<double, 16>& b,
             std::array<double, 16>* out) {
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) {
      double s = 0;
      for (int k = 0; k < 4; ++k) s += a[size_t(r * 4 + k)] * b[size_t(k * 4 + c)];
      (*out)[size_t(r * 4 + c)] = s;
    }
}

}  // namespace

std::array<double, 16> PandaFlangePose(const std::array<double, 7>& q) {
  std::array<double, 16> t = {1, 0, 0, kArmBase[0], 0, 1, 0, kArmBase[1],
                              0, 0, 1, kArmBase[2], 0, 0, 0, 1};
  for (int i = 0; i < 8; ++i) {
    const double ca = std::cos(K::alpha[size_t(i)]), sa = std::sin(K::alpha[size_t(i)]);
    const double th = i < 7 ? q[size_t(i)] : 0.0;
    const double ct = std::cos(th), st = std::sin(th), a = K::a[size_t(i)], d = K::d[size_t(i)];
    // RotX(alpha) TransX(a) RotZ(theta) TransZ(d), Craig's convention.
    const std::array<double, 16> step = {
        ct, -st, 0, a, st * ca, ct * ca, -sa, -sa * d, st * sa, ct * sa, ca, ca * d, 0, 0, 0, 1};
    std::array<double, 16> next;
    Matmul4(t, step, &next);
    t = next;
  }
  return t;
}

std::string ArmBodiesMjcf(const std::string& wrist_camera) {
  std::ostringstream x;
  x << "<body name=\"link0\" pos=\"" << kArmBase[0] << " " << kArmBase[1] << " " << kArmBase[2]
    << "\">\n"
    << R"(<geom class="arm" type="cylinder" pos="0 0 0.04" size="0.08 0.04" mass="4"/>
<geom name="pedestal" type="box" pos="0 0 -0.375" size="0.11 0.11 0.375" rgba="0.3 0.3 0.32 1"/>)"
    << "\n";
  for (int i = 0; i < 7; ++i) {
    x << "<body name=\"link" << i + 1 << "\" " << LinkPose(i) << ">\n"
      << "<joint name=\"joint" << i + 1 << "\" class=\"arm\" range=\"" << K::q_min[size_t(i)] << " "
      << K::q_max[size_t(i)] << "\" damping=\"" << kKv[size_t(i)] << "\"/>\n"
      << Capsule(kLinkGeoms[i][0], kLinkRadius[i], kMass[size_t(i)] * 0.7) << "\n"
      << Capsule(kLinkGeoms[i][1], kLinkRadius[i] * 0.9, kMass[size_t(i)] * 0.3) << "\n";
  }
  // The hand: its frame is the floating gripper's (origin at the grip point, z up when the hand
  // points down, fingers along y), the flange kFlangeToGrip above the grip point.
  x << "<body name=\"hand\" pos=\"0 0 " << K::d[7] + K::kFlangeToGrip << "\" quat=\"0 1 0 0\">\n"
    << R"(<site name="grip" pos="0 0 0" size="0.004" rgba="1 0 0 0"/>
<geom name="palm" type="box" pos="0 0 0.055" size="0.02 0.055 0.01" mass="0.4" material="metal"/>
<geom name="hand_mount" class="arm" type="cylinder" pos="0 0 0.084" size="0.018 0.019" mass="0.33"/>
)" << wrist_camera
    << "\n"
    << R"(<body name="finger_left">
  <joint name="fl" type="slide" axis="0 1 0" range="0 )"
    << kFingerTravel << R"(" damping="8"/>
  <geom name="finger_left" class="finger" pos="0 0.005 0.02"/>
</body>
<body name="finger_right">
  <joint name="fr" type="slide" axis="0 -1 0" range="0 )"
    << kFingerTravel << R"(" damping="8"/>
  <geom name="finger_right" class="finger" pos="0 -0.005 0.02"/>
</body>
</body>
)";
  for (int i = 0; i < 8; ++i) x << "</body>\n";
  return x.str();
}

std::string ArmActuatorsMjcf() {
  std::ostringstream x;
  for (int i = 0; i < 7; ++i)
    x << "<general name=\"arm" << i + 1 << "\" joint=\"joint" << i + 1
      << "\" gaintype=\"fixed\" biastype=\"affine\" gainprm=\"" << kKp[size_t(i)]
      << "\" biasprm=\"0 " << -kKp[size_t(i)] << " 0\" ctrlrange=\"" << K::q_min[size_t(i)] << " "
      << K::q_max[size_t(i)] << "\" forcerange=\"" << -kForce[size_t(i)] << " " << kForce[size_t(i)]
      << "\"/>\n";
  return x.str();
}

std::unique_ptr<ArmController> ArmController::Create(const mjModel* m, std::string* error) {
  std::unique_ptr<ArmController> c(new ArmController());
  c->m_ = m;
  for (int i = 0; i < 7; ++i) {
    const std::string j = "joint" + std::to_string(i + 1), a = "arm" + std::to_string(i + 1);
    const int jid = mj_name2id(m, mjOBJ_JOINT, j.c_str());
    const int aid = mj_name2id(m, mjOBJ_ACTUATOR, a.c_str());
    if (jid < 0 || aid < 0) {
      *error = "model lacks " + j + " or " + a;
      return nullptr;
    }
    c->qpos_[size_t(i)] = m->jnt_qposadr[jid];
    c->dof_[size_t(i)] = m->jnt_dofadr[jid];
    c->act_[size_t(i)] = aid;
  }
  c->site_ = mj_name2id(m, mjOBJ_SITE, "grip");
  if (c->site_ < 0) {
    *error = "model lacks the grip site";
    return nullptr;
  }
  c->scratch_ = mj_makeData(m);
  return c;
}

ArmController::~ArmController() {
  if (scratch_) mj_deleteData(scratch_);
}

double ArmController::Solve(const std::array<double, 3>& target, std::array<double, 7>* q) const {
  mjData* d = scratch_;
  const int nv = m_->nv;
  std::vector<mjtNum> jacp(size_t(3 * nv)), jacr(size_t(3 * nv));
  Eigen::Matrix<double, 6, 7> J;
  Eigen::Matrix<double, 6, 1> e;
  double err = 1e9;
  for (int iter = 0; iter < 60; ++iter) {
    for (int i = 0; i < 7; ++i) d->qpos[qpos_[size_t(i)]] = (*q)[size_t(i)];
    mj_kinematics(m_, d);
    mj_comPos(m_, d);
    const mjtNum* p = d->site_xpos + 3 * site_;
    const mjtNum* R = d->site_xmat + 9 * site_;  // row-major; the target is the identity
    for (int k = 0; k < 3; ++k) e(k) = target[size_t(k)] - p[k];
    // Orientation error: 0.5 sum_i (R e_i) x e_i, towards R = I (hand down, fingers along y).
    Eigen::Vector3d w = Eigen::Vector3d::Zero();
    for (int i = 0; i < 3; ++i) {
      const Eigen::Vector3d col(R[0 * 3 + i], R[1 * 3 + i], R[2 * 3 + i]);
      w += 0.5 * col.cross(Eigen::Vector3d::Unit(i));
    }
    e.tail<3>() = w;
    err = e.head<3>().norm();
    if (err < 2e-5 && w.norm() < 1e-4) break;
    mj_jacSite(m_, d, jacp.data(), jacr.data(), site_);
    for (int i = 0; i < 7; ++i)
      for (int k = 0; k < 3; ++k) {
        J(k, i) = jacp[size_t(k * nv + dof_[size_t(i)])];
        J(3 + k, i) = jacr[size_t(k * nv + dof_[size_t(i)])];
      }
    const double lambda2 = 1e-4;
    const Eigen::Matrix<double, 6, 6> A =
        J * J.transpose() + lambda2 * Eigen::Matrix<double, 6, 6>::Identity();
    const Eigen::Matrix<double, 7, 6> Jpinv =
        J.transpose() * A.ldlt().solve(Eigen::Matrix<double, 6, 6>::Identity());
    Eigen::Matrix<double, 7, 1> rest;
    for (int i = 0; i < 7; ++i) rest(i) = kArmRest[size_t(i)] - (*q)[size_t(i)];
    const Eigen::Matrix<double, 7, 1> dq =
        Jpinv * e + (Eigen::Matrix<double, 7, 7>::Identity() - Jpinv * J) * (0.1 * rest);
    const double scale = std::min(1.0, 0.5 / (dq.cwiseAbs().maxCoeff() + 1e-12));
    for (int i = 0; i < 7; ++i)
      (*q)[size_t(i)] = std::clamp((*q)[size_t(i)] + scale * dq(i), K::q_min[size_t(i)] + 1e-3,
                                   K::q_max[size_t(i)] - 1e-3);
  }
  return err;
}

std::array<double, 7> ArmController::Joints(const mjData* d) const {
  std::array<double, 7> q;
  for (int i = 0; i < 7; ++i) q[size_t(i)] = d->qpos[qpos_[size_t(i)]];
  return q;
}

std::array<double, 7> ArmController::Velocities(const mjData* d) const {
  std::array<double, 7> v;
  for (int i = 0; i < 7; ++i) v[size_t(i)] = d->qvel[dof_[size_t(i)]];
  return v;
}

void ArmController::Command(const mjData* d, const std::array<double, 3>& target, double dt,
                            std::array<double, 7>* q_target) const {
  const std::array<double, 7> now = Joints(d);
  std::array<double, 7> q = now;
  Solve(target, &q);
  for (int i = 0; i < 7; ++i) {
    const double step = K::v_max[size_t(i)] * dt;
    (*q_target)[size_t(i)] = std::clamp(q[size_t(i)], now[size_t(i)] - step, now[size_t(i)] + step);
  }
}

void ArmController::Drive(mjData* d, const std::array<double, 7>& q) const {
  for (int i = 0; i < 7; ++i) d->ctrl[act_[size_t(i)]] = q[size_t(i)];
}

void ArmController::Place(mjData* d, const std::array<double, 7>& q) const {
  for (int i = 0; i < 7; ++i) {
    d->qpos[qpos_[size_t(i)]] = q[size_t(i)];
    d->qvel[dof_[size_t(i)]] = 0;
    d->ctrl[act_[size_t(i)]] = q[size_t(i)];
  }
}

void ArmController::Compensate(mjData* d) const {
  for (int i = 0; i < 7; ++i) d->qfrc_applied[dof_[size_t(i)]] = d->qfrc_bias[dof_[size_t(i)]];
}

}  // namespace omnid::sim
