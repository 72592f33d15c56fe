// dp_native against the PyTorch reference (omnid_train's load_expert): the same random weights and
// inputs give the same conditions and noise predictions to 1e-4, for every modality. The plugin is
// loaded through the server's own loader. Fixtures come from make_parity_fixtures.py (a CTest
// fixture); without them (no torch) the tests skip.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "bev_encoder.h"
#include "bf16_gemm.h"
#include "isa_dispatch.h"
#include "omnid_plugin.hpp"
#include "omnid_safetensors.hpp"
#include "parity_inputs.h"
#include "plugin/expert.h"
#include "plugin/plugin_library.h"

namespace omnid {
namespace {

namespace fs = std::filesystem;
using omnid::sdk::SafetensorsFile;

constexpr double kTolerance = 1e-4;

const std::string kFront = std::string(OMNID_PLUGIN_DIR) + "/libomnid_dp_native.so";
const std::string kV3 =
    std::string(OMNID_PLUGIN_DIR) + "/dp_native/libomnid_dp_native_x86_64_v3.so";
const std::string kV4 =
    std::string(OMNID_PLUGIN_DIR) + "/dp_native/libomnid_dp_native_x86_64_v4.so";

// The library the server loads (CTest runs these with OMNID_DP_NATIVE_ISA=baseline, so that it
// keeps its own baseline code) or, for "x86-64-v3" / "x86-64-v4", that build directly.
std::shared_ptr<PluginLibrary> OpenPlugin(const std::string& variant = "front") {
  std::shared_ptr<PluginLibrary> lib;
  const std::string& path = variant == "front" ? kFront : variant == "x86-64-v3" ? kV3 : kV4;
  const Status s = PluginLibrary::Open(path, &lib);
  EXPECT_TRUE(s.ok()) << s.message();
  return lib;
}

bool HaveVariant(const std::string& variant) {
  if (variant == "x86-64-v3") return dp_native::cpu_has_v3() && fs::exists(kV3);
  if (variant == "x86-64-v4") return dp_native::cpu_has_v4() && fs::exists(kV4);
  return true;
}

fs::path FixtureDir(const std::string& name) {
  return fs::path(DP_NATIVE_FIXTURE_DIR) / name;
}

bool HaveFixture(const std::string& name) {
  return fs::exists(FixtureDir(name) / "parity.safetensors");
}

// (fixture, plugin build)
class PyTorchParity : public ::testing::TestWithParam<std::tuple<std::string, std::string>> {};

TEST_P(PyTorchParity, ConditionsAndNoisePredictionsMatchTheReference) {
  const auto& [name, variant] = GetParam();
  if (!HaveFixture(name)) GTEST_SKIP() << "no fixture " << FixtureDir(name) << " (torch missing?)";
  if (!HaveVariant(variant)) GTEST_SKIP() << "no " << variant << " build or CPU";
  auto lib = OpenPlugin(variant);
  ASSERT_TRUE(lib);
  std::unique_ptr<Expert> expert;
  const Status s = Expert::Create(name, lib, (FixtureDir(name) / "expert.yaml").string(), &expert);
  ASSERT_TRUE(s.ok()) << s.message();
  const ExpertSpec& spec = expert->spec();

  const SafetensorsFile ref =
      SafetensorsFile::Read((FixtureDir(name) / "parity.safetensors").string());
  const auto ref_cond = ref.floats("cond"), x_t = ref.floats("x_t"), ref_eps = ref.floats("eps");
  const auto t = ref.ints("t");
  const int64_t rows = ref.entry("cond").shape[0], obs_dim = ref.entry("cond").shape[1];
  ASSERT_GE(spec.cond_dim, obs_dim);
  ASSERT_EQ(ref.entry("x_t").shape, (std::vector<int64_t>{rows, spec.horizon, spec.action_dim}));

  Inputs in;
  MakeInputs(ref, spec, rows, &in);
  std::vector<float> cond(size_t(rows * spec.cond_dim));
  Status st = expert->Encode(in.batch, cond.data());
  ASSERT_TRUE(st.ok()) << st.message();
  double cond_err = 0;
  for (int64_t b = 0; b < rows; ++b) {
    std::vector<float> r(ref_cond.begin() + b * obs_dim, ref_cond.begin() + (b + 1) * obs_dim);
    cond_err = std::max(cond_err, MaxAbsDiff(cond.data() + b * spec.cond_dim, r, size_t(obs_dim)));
  }

  std::vector<float> eps(x_t.size());
  if (spec.family == OMNID_FAMILY_DDPM) {
    st = expert->Predict(rows, x_t.data(), t.data(), cond.data(), eps.data());
  } else {
    const auto level = ref.floats("level");
    st = expert->PredictLevel(rows, x_t.data(), level.data(), cond.data(), eps.data());
  }
  ASSERT_TRUE(st.ok()) << st.message();
  const double eps_err = MaxAbsDiff(eps.data(), ref_eps, eps.size());
  double eps_max = 0;
  for (float v : ref_eps) eps_max = std::max(eps_max, double(std::fabs(v)));

  std::cout << "[parity] " << name << " (" << lib->table().version << "): cond max abs err "
            << cond_err << ", eps max abs err " << eps_err << " (|eps| max " << eps_max << ")\n";
  RecordProperty("cond_max_abs_err", std::to_string(cond_err));
  RecordProperty("eps_max_abs_err", std::to_string(eps_err));
  EXPECT_LT(cond_err, kTolerance);
  EXPECT_LT(eps_err, kTolerance);
  EXPECT_GT(eps_max, 0.01) << "degenerate fixture";
}

TEST_P(PyTorchParity, ARowGivesTheSameResultAloneAsInsideTheBatch) {
  const auto& [name, variant] = GetParam();
  if (!HaveFixture(name)) GTEST_SKIP() << "no fixture " << FixtureDir(name);
  if (!HaveVariant(variant)) GTEST_SKIP() << "no " << variant << " build or CPU";
  auto lib = OpenPlugin(variant);
  ASSERT_TRUE(lib);
  std::unique_ptr<Expert> expert;
  ASSERT_TRUE(Expert::Create(name, lib, (FixtureDir(name) / "expert.yaml").string(), &expert).ok());
  const ExpertSpec& spec = expert->spec();
  const SafetensorsFile ref =
      SafetensorsFile::Read((FixtureDir(name) / "parity.safetensors").string());
  const int64_t rows = ref.entry("cond").shape[0];
  const auto x_t = ref.floats("x_t");
  const auto t = ref.ints("t");
  const size_t chunk = size_t(spec.horizon * spec.action_dim);

  Inputs all, one;
  MakeInputs(ref, spec, rows, &all);
  MakeInputs(ref, spec, 1, &one);
  std::vector<float> cond_all(size_t(rows * spec.cond_dim)), cond_one(size_t(spec.cond_dim));
  ASSERT_TRUE(expert->Encode(all.batch, cond_all.data()).ok());
  ASSERT_TRUE(expert->Encode(one.batch, cond_one.data()).ok());
  std::vector<float> eps_all(x_t.size()), eps_one(chunk);
  if (spec.family == OMNID_FAMILY_DDPM) {
    ASSERT_TRUE(expert->Predict(rows, x_t.data(), t.data(), cond_all.data(), eps_all.data()).ok());
    ASSERT_TRUE(expert->Predict(1, x_t.data(), t.data(), cond_one.data(), eps_one.data()).ok());
  } else {
    const auto level = ref.floats("level");
    ASSERT_TRUE(
        expert->PredictLevel(rows, x_t.data(), level.data(), cond_all.data(), eps_all.data()).ok());
    ASSERT_TRUE(
        expert->PredictLevel(1, x_t.data(), level.data(), cond_one.data(), eps_one.data()).ok());
  }
  const std::vector<float> first_cond(cond_all.begin(), cond_all.begin() + spec.cond_dim);
  const std::vector<float> first_eps(eps_all.begin(), eps_all.begin() + long(chunk));
  // Bit for bit, not within a tolerance: which requests share a batch depends on timing, and a
  // closed-loop episode amplifies a last-bit difference into another trajectory, so a rerun with
  // the same seeds would not repeat.
  EXPECT_EQ(MaxAbsDiff(cond_one.data(), first_cond, first_cond.size()), 0.0);
  EXPECT_EQ(MaxAbsDiff(eps_one.data(), first_eps, chunk), 0.0);
}

// vjp (ABI 1.4, rtc's guidance): the backward pass of every layer the expert's network has
// (U-Net: conv1d, transposed conv1d, GroupNorm, Mish, FiLM, linear; transformer: attention,
// adaLN modulation, LayerNorm, GELU, linear) matches PyTorch autograd through the whole network
// and the family's scalings.
TEST_P(PyTorchParity, VjpMatchesAutograd) {
  const auto& [name, variant] = GetParam();
  if (!HaveFixture(name)) GTEST_SKIP() << "no fixture " << FixtureDir(name);
  if (!HaveVariant(variant)) GTEST_SKIP() << "no " << variant << " build or CPU";
  auto lib = OpenPlugin(variant);
  ASSERT_TRUE(lib);
  std::unique_ptr<Expert> expert;
  ASSERT_TRUE(Expert::Create(name, lib, (FixtureDir(name) / "expert.yaml").string(), &expert).ok());
  ASSERT_TRUE(expert->has_vjp());
  const ExpertSpec& spec = expert->spec();
  const SafetensorsFile ref =
      SafetensorsFile::Read((FixtureDir(name) / "parity.safetensors").string());
  if (!ref.tensors().count("vjp")) GTEST_SKIP() << "fixture without vjp (regenerate it)";
  const int64_t rows = ref.entry("cond").shape[0];
  const auto x_t = ref.floats("x_t"), cot = ref.floats("cotangent"), want = ref.floats("vjp");
  Inputs in;
  MakeInputs(ref, spec, rows, &in);
  std::vector<float> cond(size_t(rows * spec.cond_dim));
  ASSERT_TRUE(expert->Encode(in.batch, cond.data()).ok());
  std::vector<float> level(static_cast<size_t>(rows));
  if (spec.family == OMNID_FAMILY_DDPM) {
    const auto t = ref.ints("t");
    for (int64_t b = 0; b < rows; ++b) level[size_t(b)] = float(t[size_t(b)]);
  } else {
    level = ref.floats("level");
  }
  std::vector<float> got(x_t.size());
  const Status st =
      expert->Vjp(rows, x_t.data(), level.data(), cond.data(), cot.data(), got.data());
  ASSERT_TRUE(st.ok()) << st.message();
  const double err = MaxAbsDiff(got.data(), want, got.size());
  double scale = 0;
  for (float v : want) scale = std::max(scale, double(std::fabs(v)));
  std::cout << "[parity] " << name << " vjp max abs err " << err << " (|vjp| max " << scale
            << ")\n";
  EXPECT_LT(err, 1e-4 * std::max(1.0, scale));
  EXPECT_GT(scale, 1e-3) << "degenerate fixture";
}

// Per-frame encoding: combine_frames of each step's encode_frame is encode of the history.
TEST_P(PyTorchParity, FramesEncodedOneByOneCombineToTheCondition) {
  const auto& [name, variant] = GetParam();
  if (!HaveFixture(name)) GTEST_SKIP() << "no fixture " << FixtureDir(name);
  if (!HaveVariant(variant)) GTEST_SKIP() << "no " << variant << " build or CPU";
  auto lib = OpenPlugin(variant);
  ASSERT_TRUE(lib);
  std::unique_ptr<Expert> expert;
  ASSERT_TRUE(Expert::Create(name, lib, (FixtureDir(name) / "expert.yaml").string(), &expert).ok());
  const ExpertSpec& spec = expert->spec();
  ASSERT_GT(spec.frame_dim, 0);
  const SafetensorsFile ref =
      SafetensorsFile::Read((FixtureDir(name) / "parity.safetensors").string());
  const int64_t rows = ref.entry("cond").shape[0];
  Inputs in;
  MakeInputs(ref, spec, rows, &in);
  ExpectFramesCombineToCondition(*expert, in, rows, 1e-6);
  // One row's frames one at a time: fewer frames than threads, where a BEV expert runs each
  // view's backbone as its own task before the frame's attention.
  Inputs one;
  MakeInputs(ref, spec, 1, &one);
  ExpectFramesCombineToCondition(*expert, one, 1, 1e-6);
}

INSTANTIATE_TEST_SUITE_P(
    Experts, PyTorchParity,
    ::testing::Combine(::testing::Values("state", "rgb", "depth", "pointcloud", "rgb_nonsquare",
                                         "state_extra", "rgb_mask", "rgb_dual_resolution",
                                         "rgb_dit", "pointcloud_dit_consistency", "state_dp_prefix",
                                         "state_default_size", "rgb_default_size",
                                         "pointcloud_default_size", "pointcloud_edm",
                                         "rgb_consistency", "state_flow", "bev",
                                         "bev_default_size"),
                       ::testing::Values("front", "x86-64-v3", "x86-64-v4")),
    [](const ::testing::TestParamInfo<std::tuple<std::string, std::string>>& p) {
      const std::string& isa = std::get<1>(p.param);
      std::string v = isa == "front" ? "served" : isa == "x86-64-v3" ? "x86_64_v3" : "x86_64_v4";
      return std::get<0>(p.param) + "_" + v;
    });

// Every expert of the process shares one thread pool; the server calls two experts at once (one
// batch encoding on the encode thread while another denoises on the engine thread), and the call
// that finds the pool busy runs alone on its thread. Either way each gives what it gives alone.
TEST(SharedPool, TwoExpertsCalledAtOnceGiveWhatEachGivesAlone) {
  const std::vector<std::string> names = {"rgb", "pointcloud"};
  for (const auto& n : names)
    if (!HaveFixture(n)) GTEST_SKIP() << "no fixture " << FixtureDir(n);
  auto lib = OpenPlugin();
  ASSERT_TRUE(lib);
  struct Case {
    std::unique_ptr<Expert> expert;
    Inputs in;
    int64_t rows = 0;
    std::vector<float> x_t;
    std::vector<int64_t> t;
    std::vector<float> cond, eps;  // alone
  };
  std::vector<Case> cases(names.size());
  for (size_t i = 0; i < names.size(); ++i) {
    Case& c = cases[i];
    ASSERT_TRUE(
        Expert::Create(names[i], lib, (FixtureDir(names[i]) / "expert.yaml").string(), &c.expert)
            .ok());
    ASSERT_EQ(c.expert->spec().family, OMNID_FAMILY_DDPM);
    const SafetensorsFile ref =
        SafetensorsFile::Read((FixtureDir(names[i]) / "parity.safetensors").string());
    c.rows = ref.entry("cond").shape[0];
    c.x_t = ref.floats("x_t");
    c.t = ref.ints("t");
    MakeInputs(ref, c.expert->spec(), c.rows, &c.in);
    c.cond.resize(size_t(c.rows * c.expert->spec().cond_dim));
    c.eps.resize(c.x_t.size());
    ASSERT_TRUE(c.expert->Encode(c.in.batch, c.cond.data()).ok());
    ASSERT_TRUE(
        c.expert->Predict(c.rows, c.x_t.data(), c.t.data(), c.cond.data(), c.eps.data()).ok());
  }
  std::vector<double> worst(names.size(), 0.0);
  std::vector<std::string> errors(names.size());
  std::vector<std::thread> threads;
  for (size_t i = 0; i < names.size(); ++i) {
    threads.emplace_back([&, i] {
      Case& c = cases[i];
      std::vector<float> cond(c.cond.size()), eps(c.eps.size());
      for (int k = 0; k < 30; ++k) {
        Status s = c.expert->Encode(c.in.batch, cond.data());
        if (s.ok())
          s = c.expert->Predict(c.rows, c.x_t.data(), c.t.data(), cond.data(), eps.data());
        if (!s.ok()) {
          errors[i] = s.message();
          return;
        }
        worst[i] = std::max({worst[i], MaxAbsDiff(cond.data(), c.cond, cond.size()),
                             MaxAbsDiff(eps.data(), c.eps, eps.size())});
      }
    });
  }
  for (auto& t : threads) t.join();
  for (size_t i = 0; i < names.size(); ++i) {
    EXPECT_EQ(errors[i], "") << names[i];
    EXPECT_EQ(worst[i], 0.0) << names[i];
  }
}

// Without OMNID_DP_NATIVE_ISA the library the server loads hands out the x86-64-v3 build's table
// on a CPU that runs it (CTest runs this once without the variable).
// The BEV projection and sampling convention on a hand-computed case: a camera at the origin
// looking along +z (identity world-from-camera), fx = fy = 10, cx = cy = 4.5 on a 10 x 10 image.
TEST(BevProjection, APointOnTheAxisLandsOnThePrincipalPointNormalized) {
  float cam[20] = {10, 10, 4.5f, 4.5f};
  for (int i = 0; i < 4; ++i) cam[4 + i * 5] = 1;
  const dp_native::Projection p = dp_native::ProjectPoint(cam, {0.0f, 0.0f, 1.0f}, 10, 10);
  EXPECT_TRUE(p.valid);
  EXPECT_FLOAT_EQ(p.u, 0.5f);  // pixel 4.5 has its centre at u_n = (4.5 + 0.5) / 10
  EXPECT_FLOAT_EQ(p.v, 0.5f);
  // x = 0.2 at depth 1 is 2 pixels right of the principal point.
  EXPECT_FLOAT_EQ(dp_native::ProjectPoint(cam, {0.2f, 0.0f, 1.0f}, 10, 10).u, 0.7f);
  EXPECT_FALSE(dp_native::ProjectPoint(cam, {0.0f, 0.0f, -1.0f}, 10, 10).valid)
      << "behind the camera";
  EXPECT_FALSE(dp_native::ProjectPoint(cam, {1.0f, 0.0f, 1.0f}, 10, 10).valid)
      << "outside the image";
}

TEST(BevProjection, APixelCentreReadsExactlyThatPixelAndOutsideReadsZero) {
  // A 2-channel 4 x 5 map whose pixel (row r, column c) holds (10 r + c, -1).
  const int h = 4, w = 5;
  dp_native::Matrix map(2, h * w);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      map(0, r * w + c) = float(10 * r + c);
      map(1, r * w + c) = -1.0f;
    }
  auto at = [&](float u, float v) {
    float out[2] = {0, 0};
    dp_native::BilinearAccumulate(map, h, w, 0, 2, u, v, 1.0f, out);
    return std::vector<float>{out[0], out[1]};
  };
  // The centre of pixel (2, 3) is at u_n = (3 + 0.5) / 5, v_n = (2 + 0.5) / 4.
  EXPECT_EQ(at(3.5f / 5, 2.5f / 4), (std::vector<float>{23.0f, -1.0f}));
  // Halfway between columns 1 and 2 of row 0.
  EXPECT_FLOAT_EQ(at(2.0f / 5, 0.5f / 4)[0], 1.5f);
  // Zero padding: far outside reads nothing; half a pixel past the edge reads half the edge pixel.
  EXPECT_EQ(at(3.0f, 3.0f), (std::vector<float>{0.0f, 0.0f}));
  EXPECT_FLOAT_EQ(at(1.0f, 0.5f / 4)[0], 0.5f * 4.0f);
}

// A view that sees none of the anchors contributes nothing: with the wrist camera turned away,
// its image can be anything.
TEST(BevProjection, AViewThatSeesNoAnchorDoesNotChangeTheCondition) {
  if (!HaveFixture("bev")) GTEST_SKIP() << "no fixtures";
  auto lib = OpenPlugin();
  ASSERT_TRUE(lib);
  std::unique_ptr<Expert> expert;
  ASSERT_TRUE(Expert::Create("b", lib, (FixtureDir("bev") / "expert.yaml").string(), &expert).ok());
  const ExpertSpec& spec = expert->spec();
  const SafetensorsFile ref =
      SafetensorsFile::Read((FixtureDir("bev") / "parity.safetensors").string());
  Inputs in;
  MakeInputs(ref, spec, 1, &in);
  size_t wrist_rgb = 0, wrist_cam = 0;
  for (size_t i = 0; i < spec.inputs.size(); ++i) {
    if (spec.inputs[i].name == "wrist_rgb") wrist_rgb = i;
    if (spec.inputs[i].name == "wrist_camera") wrist_cam = i;
  }
  ASSERT_GT(wrist_cam, 0u);
  // Turn the wrist camera around (flip its z and x axes): everything is now behind it.
  auto& cam = in.floats[wrist_cam];
  for (size_t s = 0; s < cam.size() / 20; ++s)
    for (int r = 0; r < 3; ++r) {
      cam[s * 20 + 4 + size_t(r) * 4 + 0] *= -1;
      cam[s * 20 + 4 + size_t(r) * 4 + 2] *= -1;
    }
  std::vector<float> a(size_t(spec.cond_dim)), b(size_t(spec.cond_dim));
  ASSERT_TRUE(expert->Encode(in.batch, a.data()).ok());
  for (auto& px : in.bytes[wrist_rgb]) px = uint8_t(255 - px);
  ASSERT_TRUE(expert->Encode(in.batch, b.data()).ok());
  EXPECT_EQ(a, b);
}

TEST(IsaDispatch, TheServedLibraryPicksTheBuildForTheCpu) {
  auto lib = OpenPlugin();
  ASSERT_TRUE(lib);
  const std::string version = lib->table().version;
  const char* force = std::getenv("OMNID_DP_NATIVE_ISA");
  const std::string cap = force != nullptr ? force : "";
  if (cap == "baseline")
    EXPECT_EQ(version, "1.0.0+baseline");
  else if (cap.empty() && dp_native::cpu_has_v4() && fs::exists(kV4))
    EXPECT_EQ(version, "1.0.0+x86-64-v4");
  else if ((cap.empty() || cap == "x86-64-v3") && dp_native::cpu_has_v3() && fs::exists(kV3))
    EXPECT_EQ(version, "1.0.0+x86-64-v3");
  else
    EXPECT_EQ(version, "1.0.0+baseline");
}

TEST(DeclaredInputs, FollowExpertYaml) {
  if (!HaveFixture("rgb_nonsquare") || !HaveFixture("pointcloud") || !HaveFixture("state_extra"))
    GTEST_SKIP() << "no fixtures";
  auto lib = OpenPlugin();
  ASSERT_TRUE(lib);
  std::unique_ptr<Expert> rgb, pc, st;
  ASSERT_TRUE(
      Expert::Create("r", lib, (FixtureDir("rgb_nonsquare") / "expert.yaml").string(), &rgb).ok());
  ASSERT_TRUE(
      Expert::Create("p", lib, (FixtureDir("pointcloud") / "expert.yaml").string(), &pc).ok());
  ASSERT_TRUE(
      Expert::Create("s", lib, (FixtureDir("state_extra") / "expert.yaml").string(), &st).ok());

  const auto& ri = rgb->spec().inputs;
  ASSERT_EQ(ri.size(), 2u);
  EXPECT_EQ(ri[0].kind, OMNID_INPUT_RGB);
  EXPECT_EQ(ri[0].name, "front_rgb");
  EXPECT_EQ(ri[0].cameras, std::vector<std::string>{"front"});
  EXPECT_EQ(ri[0].height, 40);
  EXPECT_EQ(ri[0].width, 48);
  EXPECT_EQ(ri[1].kind, OMNID_INPUT_PROPRIO);
  EXPECT_EQ(ri[1].length, 4);
  EXPECT_EQ(rgb->spec().modality, "rgb");

  const auto& pi = pc->spec().inputs;
  ASSERT_EQ(pi.size(), 2u);
  EXPECT_EQ(pi[0].kind, OMNID_INPUT_POINTCLOUD);
  EXPECT_EQ(pi[0].cameras, (std::vector<std::string>{"front", "side"}));
  EXPECT_EQ(pi[0].num_points, 64);
  EXPECT_FLOAT_EQ(pi[0].bounds_min[2], 0.005f);
  EXPECT_FLOAT_EQ(pi[0].bounds_max[2], 0.6f);

  const auto& si = st->spec().inputs;
  ASSERT_EQ(si.size(), 2u);
  EXPECT_EQ(si[1].kind, OMNID_INPUT_EXTRA);
  EXPECT_EQ(si[1].name, "object");
  EXPECT_EQ(si[1].length, 3);
  // The server un-normalizes with the action statistics.
  EXPECT_EQ(st->spec().action_min, (std::vector<float>{-0.3f, -0.3f, 0.0f, -1.0f}));
  EXPECT_EQ(st->spec().action_max, (std::vector<float>{0.3f, 0.3f, 0.4f, 1.0f}));
  EXPECT_EQ(st->spec().schedule.num_train_timesteps, 100);
  EXPECT_EQ(st->spec().schedule.beta_schedule, OMNID_BETA_SQUAREDCOS_CAP_V2);
}

TEST(Refusals, AMissingTensorIsNamed) {
  if (!HaveFixture("state_missing_tensor")) GTEST_SKIP() << "no fixtures";
  auto lib = OpenPlugin();
  ASSERT_TRUE(lib);
  std::unique_ptr<Expert> e;
  const Status s =
      Expert::Create("m", lib, (FixtureDir("state_missing_tensor") / "expert.yaml").string(), &e);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("noise_pred_net.mid_modules.1.cond_encoder.1.bias"), std::string::npos)
      << s.message();
}

TEST(Refusals, AWrongInputShapeIsInvalidArgument) {
  if (!HaveFixture("state")) GTEST_SKIP() << "no fixtures";
  auto lib = OpenPlugin();
  ASSERT_TRUE(lib);
  // Through the C ABI itself: the server's wrapper maps every plugin error to INTERNAL.
  const omnid_expert_api* api = lib->table().expert;
  const std::string yaml = (FixtureDir("state") / "expert.yaml").string();
  const std::string dir = FixtureDir("state").string();
  omnid_create_args args{};
  args.config_path = yaml.c_str();
  args.model_dir = dir.c_str();
  char text[512] = {0};
  omnid_error err{text, sizeof(text)};
  void* e = nullptr;
  ASSERT_EQ(api->create(&args, &e, &err), OMNID_OK) << text;
  std::vector<float> proprio(2 * 3, 0.0f);
  omnid_tensor t{"proprio", OMNID_DTYPE_F32, 3, {1, 2, 3, 0, 0, 0}, proprio.data()};
  const char* ids[] = {""};
  omnid_observation_batch obs{1, 2, 1, &t, ids, ids};
  std::vector<float> cond(4096);
  EXPECT_EQ(api->encode(e, &obs, cond.data(), &err), OMNID_ERR_INVALID_ARGUMENT);
  EXPECT_NE(std::string(text).find("proprio: expected f32 [1, 2, 4]"), std::string::npos) << text;
  api->destroy(e);
}

}  // namespace
}  // namespace omnid

namespace omnid {
namespace {

// A copy of fixture `name`'s folder whose expert.yaml has `line` added under `section` (or at the
// top level when section is empty).
fs::path FixtureWith(const std::string& name, const std::string& section, const std::string& line) {
  const fs::path dir = fs::temp_directory_path() / ("omnid_keys_" + name + "_" +
                                                    std::to_string(std::hash<std::string>{}(line)));
  fs::remove_all(dir);
  fs::copy(FixtureDir(name), dir, fs::copy_options::recursive);
  std::ifstream in(dir / "expert.yaml");
  std::string text, l;
  while (std::getline(in, l)) {
    text += l + "\n";
    if (!section.empty() && l == section + ":") text += "  " + line + "\n";
  }
  if (section.empty()) text += line + "\n";
  std::ofstream(dir / "expert.yaml") << text;
  return dir;
}

TEST(DeclaredKeys, AnUnknownKeyIsInvalidArgumentNamingTheNearestKnownOne) {
  if (!HaveFixture("rgb_nonsquare")) GTEST_SKIP() << "no fixtures";
  auto lib = OpenPlugin();
  ASSERT_TRUE(lib);
  for (const auto& [section, line, named, nearest] :
       std::vector<std::tuple<std::string, std::string, std::string, std::string>>{
           {"rgb", "crop_heigth: 30", "rgb.crop_heigth", "crop_height"},
           {"", "n_obs_step: 2", "n_obs_step", "n_obs_steps"},
           {"", "sampler_hint: fast", "sampler_hint", ""}}) {
    const fs::path dir = FixtureWith("rgb_nonsquare", section, line);
    std::unique_ptr<Expert> e;
    const Status s = Expert::Create("r", lib, (dir / "expert.yaml").string(), &e);
    ASSERT_FALSE(s.ok()) << line;
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << s.message();
    EXPECT_NE(s.message().find((dir / "expert.yaml").string()), std::string::npos) << s.message();
    EXPECT_NE(s.message().find("unknown key '" + named + "'"), std::string::npos) << s.message();
    if (!nearest.empty())
      EXPECT_NE(s.message().find("did you mean '" + nearest + "'"), std::string::npos)
          << s.message();
    else
      EXPECT_EQ(s.message().find("did you mean"), std::string::npos) << s.message();
    fs::remove_all(dir);
  }
}

// ---- precision: bf16 (bf16_gemm.h) ----

TEST(Bf16, RoundsToTheNearestBfloat16TiesToEven) {
  EXPECT_EQ(dp_native::round_bf16(1.0f), 1.0f);
  EXPECT_EQ(dp_native::round_bf16(1.0f + 0x1p-8f), 1.0f);  // halfway: to the even neighbour
  EXPECT_EQ(dp_native::round_bf16(1.0f + 0x1p-8f + 0x1p-10f), 1.0f + 0x1p-7f);
  EXPECT_EQ(dp_native::round_bf16(1.0f + 3 * 0x1p-8f), 1.0f + 0x1p-6f);  // halfway, up to even
  EXPECT_EQ(dp_native::round_bf16(-2.5f), -2.5f);
  EXPECT_TRUE(std::isnan(dp_native::round_bf16(std::nanf(""))));
  EXPECT_EQ(dp_native::round_bf16(std::numeric_limits<float>::max()),
            std::numeric_limits<float>::infinity());  // past bf16's largest, 3.39e38
}

// The AVX512_BF16 kernel against the same rounded operands multiplied in float32, on shapes that
// leave partial blocks of rows, inputs and columns.
TEST(Bf16, TheKernelEqualsTheRoundedFloat32Product) {
  if (!dp_native::cpu_has_bf16()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  std::srand(7);
  const auto uniform = [](Eigen::Index r, Eigen::Index c) {
    return Eigen::MatrixXf(Eigen::MatrixXf::Random(r, c));
  };
  for (const auto& [out, in, cols] : std::vector<std::tuple<int, int, int>>{
           {4, 128, 16}, {128, 384, 1}, {33, 7, 9}, {64, 27, 200}, {17, 1, 3}, {512, 128, 256}}) {
    dp_native::Bf16Weights wb;
    const Eigen::MatrixXf w = uniform(out, in), x = uniform(in, cols);
    wb.pack(w);
    Eigen::MatrixXf fast, ref;
    wb.multiply(x, &fast);
    wb.multiply(x, &ref, /*emulated=*/true);
    ASSERT_EQ(fast.rows(), out);
    ASSERT_EQ(fast.cols(), cols);
    // Both sum the same exact products; only the order of the float32 sums differs.
    const Eigen::MatrixXf bound = (w.cwiseAbs() * x.cwiseAbs()).array() * 1e-6f + 1e-7f;
    EXPECT_TRUE(((fast - ref).cwiseAbs().array() <= bound.array()).all())
        << out << "x" << in << "x" << cols << ": max diff " << (fast - ref).cwiseAbs().maxCoeff();
    // And the rounding is bf16's: within 2^-8 of each operand, so near the float32 product.
    const Eigen::MatrixXf exact = w * x;
    EXPECT_TRUE(((ref - exact).cwiseAbs().array() <=
                 (w.cwiseAbs() * x.cwiseAbs()).array() * 0x1p-7f + 1e-6f)
                    .all());
  }
}

// An expert with `precision: bf16` gives the float32 expert's conditions and noise predictions
// within 3 % of the largest |eps| (measured: 0.3-1 % for U-Net, transformer, point-cloud and
// state experts, 1.3 % for BEV; docs/performance.md gives the closed-loop figures).
TEST(Bf16, AnExpertInBf16IsWithinThreePercentOfFloat32) {
  auto lib = OpenPlugin();
  ASSERT_TRUE(lib);
  for (const std::string name : {"rgb", "rgb_dit", "pointcloud_dit_consistency", "state", "bev"}) {
    if (!HaveFixture(name)) GTEST_SKIP() << "no fixtures";
    const fs::path dir = FixtureWith(name, "", "precision: bf16");
    std::unique_ptr<Expert> fp32, bf16;
    ASSERT_TRUE(Expert::Create(name, lib, (FixtureDir(name) / "expert.yaml").string(), &fp32).ok());
    const Status s = Expert::Create(name, lib, (dir / "expert.yaml").string(), &bf16);
    ASSERT_TRUE(s.ok()) << s.message();
    const ExpertSpec& spec = fp32->spec();
    const SafetensorsFile ref =
        SafetensorsFile::Read((FixtureDir(name) / "parity.safetensors").string());
    const int64_t rows = ref.entry("cond").shape[0];
    Inputs in;
    MakeInputs(ref, spec, rows, &in);
    const auto x_t = ref.floats("x_t");
    const auto t = ref.ints("t");
    std::vector<float> cond[2], eps[2];
    for (int k = 0; k < 2; ++k) {
      Expert& e = k == 0 ? *fp32 : *bf16;
      cond[k].resize(size_t(rows * spec.cond_dim));
      eps[k].resize(x_t.size());
      ASSERT_TRUE(e.Encode(in.batch, cond[k].data()).ok());
      const Status p = spec.family == OMNID_FAMILY_DDPM
                           ? e.Predict(rows, x_t.data(), t.data(), cond[k].data(), eps[k].data())
                           : e.PredictLevel(rows, x_t.data(), ref.floats("level").data(),
                                            cond[k].data(), eps[k].data());
      ASSERT_TRUE(p.ok()) << p.message();
    }
    double eps_max = 0, cond_max = 0;
    for (float v : eps[0]) eps_max = std::max(eps_max, double(std::fabs(v)));
    for (float v : cond[0]) cond_max = std::max(cond_max, double(std::fabs(v)));
    const double eps_err = MaxAbsDiff(eps[1].data(), eps[0], eps[0].size());
    const double cond_err = MaxAbsDiff(cond[1].data(), cond[0], cond[0].size());
    std::cout << "[bf16] " << name << ": cond max abs err " << cond_err << " (|cond| max "
              << cond_max << "), eps max abs err " << eps_err << " (|eps| max " << eps_max << ")\n";
    EXPECT_LT(eps_err, 0.03 * eps_max) << name;
    EXPECT_LT(cond_err, 0.03 * cond_max) << name;
    EXPECT_GT(eps_err, 0.0) << name << ": bf16 changed nothing (not applied?)";
    fs::remove_all(dir);
  }
}

TEST(Bf16, AnUnknownPrecisionIsInvalidArgumentNamingTheKey) {
  if (!HaveFixture("state")) GTEST_SKIP() << "no fixtures";
  auto lib = OpenPlugin();
  ASSERT_TRUE(lib);
  const fs::path dir = FixtureWith("state", "", "precision: fp16");
  std::unique_ptr<Expert> e;
  const Status s = Expert::Create("s", lib, (dir / "expert.yaml").string(), &e);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << s.message();
  EXPECT_NE(s.message().find("precision"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("fp16"), std::string::npos) << s.message();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace omnid
