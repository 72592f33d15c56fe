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
#include <tuple>
#include <vector>

#include "bev_encoder.h"
#include "bf16_gemm.h"
#include "dp_native_test_util.h"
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
