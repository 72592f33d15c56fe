// The torchscript plugin through the server's own loader, on fixtures make_torchscript_fixtures.py
// writes at test time (a CTest fixture; without torch they are absent and the tests skip):
//  - exported omnid_train experts and imported LeRobot checkpoints give the conditions and model
//    outputs of their PyTorch references to 1e-4, and encode per frame as they encode histories;
//  - the shipped lift experts served through torchscript give the chunks dp_native gives, to
//    1e-4, for the same requests and seeds, through the real batcher;
//  - a device the build lacks, a missing module and a module that disagrees with expert.yaml are
//    refused at load naming the key; a wrong input is INVALID_ARGUMENT naming it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <future>
#include <iostream>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "config/server_config.h"
#include "engine/batcher.h"
#include "engine/generation.h"
#include "engine/policy.h"
#include "metrics/metrics.h"
#include "omnid_safetensors.hpp"
#include "parity_inputs.h"
#include "plugin/expert.h"
#include "plugin/plugin_library.h"
#include "service/mapping.h"

namespace omnid {
namespace {

namespace fs = std::filesystem;
using omnid::sdk::SafetensorsFile;

constexpr double kTolerance = 1e-4;
const fs::path kFixtures = TORCHSCRIPT_FIXTURE_DIR;

std::shared_ptr<PluginLibrary> OpenPlugin() {
  std::shared_ptr<PluginLibrary> lib;
  const Status s =
      PluginLibrary::Open(std::string(OMNID_PLUGIN_DIR) + "/libomnid_torchscript.so", &lib);
  EXPECT_TRUE(s.ok()) << s.message();
  return lib;
}

Status Create(const std::string& name, const std::string& yaml, std::unique_ptr<Expert>* out) {
  auto lib = OpenPlugin();
  if (!lib) return Internal("no plugin");
  return Expert::Create(name, lib, (kFixtures / name / yaml).string(), out);
}

bool HaveFixture(const std::string& name) {
  return fs::exists(kFixtures / name / "parity.safetensors");
}

class TorchScriptParity : public ::testing::TestWithParam<std::string> {};

TEST_P(TorchScriptParity, ConditionsAndModelOutputsMatchTheReference) {
  const std::string name = GetParam();
  if (!HaveFixture(name)) GTEST_SKIP() << "no fixture " << kFixtures / name << " (torch missing?)";
  std::unique_ptr<Expert> expert;
  const Status s = Create(name, "expert.yaml", &expert);
  ASSERT_TRUE(s.ok()) << s.message();
  const ExpertSpec& spec = expert->spec();
  const SafetensorsFile ref =
      SafetensorsFile::Read((kFixtures / name / "parity.safetensors").string());
  const auto ref_cond = ref.floats("cond"), x_t = ref.floats("x_t"), ref_out = ref.floats("eps");
  const auto t = ref.ints("t");
  const auto level = ref.floats("level");
  const int64_t rows = ref.entry("cond").shape[0];
  ASSERT_EQ(ref.entry("cond").shape[1], spec.cond_dim);

  Inputs all, one;
  MakeInputs(ref, spec, rows, &all);
  MakeInputs(ref, spec, 1, &one);
  std::vector<float> cond(size_t(rows * spec.cond_dim)), cond_one(size_t(spec.cond_dim));
  Status st = expert->Encode(all.batch, cond.data());
  ASSERT_TRUE(st.ok()) << st.message();
  ASSERT_TRUE(expert->Encode(one.batch, cond_one.data()).ok());
  std::vector<float> out(x_t.size()), out_one(size_t(spec.horizon * spec.action_dim));
  if (spec.family == OMNID_FAMILY_DDPM) {
    st = expert->Predict(rows, x_t.data(), t.data(), cond.data(), out.data());
    ASSERT_TRUE(expert->Predict(1, x_t.data(), t.data(), cond.data(), out_one.data()).ok());
  } else {
    st = expert->PredictLevel(rows, x_t.data(), level.data(), cond.data(), out.data());
    ASSERT_TRUE(
        expert->PredictLevel(1, x_t.data(), level.data(), cond.data(), out_one.data()).ok());
  }
  ASSERT_TRUE(st.ok()) << st.message();
  const double cond_err = MaxAbsDiff(cond.data(), ref_cond, cond.size());
  const double out_err = MaxAbsDiff(out.data(), ref_out, out.size());
  double out_max = 0;
  for (float v : ref_out) out_max = std::max(out_max, double(std::fabs(v)));
  std::cout << "[parity] " << name << ": cond max abs err " << cond_err
            << ", model output max abs err " << out_err << " (|output| max " << out_max << ")\n";
  EXPECT_LT(cond_err, kTolerance);
  EXPECT_LT(out_err, kTolerance);
  EXPECT_GT(out_max, 0.01) << "degenerate fixture";
  // A row alone gives what it gives inside the batch.
  EXPECT_LT(
      MaxAbsDiff(cond_one.data(), std::vector<float>(cond.begin(), cond.begin() + spec.cond_dim),
                 size_t(spec.cond_dim)),
      1e-5);
  EXPECT_LT(MaxAbsDiff(out_one.data(),
                       std::vector<float>(out.begin(), out.begin() + long(out_one.size())),
                       out_one.size()),
            1e-5);
}

// Exports and imports encode per frame: the frames combined give the condition of the history.
TEST_P(TorchScriptParity, FramesEncodedOneByOneCombineToTheCondition) {
  const std::string name = GetParam();
  if (!HaveFixture(name)) GTEST_SKIP() << "no fixture " << kFixtures / name;
  std::unique_ptr<Expert> expert;
  ASSERT_TRUE(Create(name, "expert.yaml", &expert).ok());
  const SafetensorsFile ref =
      SafetensorsFile::Read((kFixtures / name / "parity.safetensors").string());
  const int64_t rows = ref.entry("cond").shape[0];
  Inputs in;
  MakeInputs(ref, expert->spec(), rows, &in);
  ExpectFramesCombineToCondition(*expert, in, rows, 1e-5);
}

// ABI 1.4: vjp through the module by libtorch's autograd equals PyTorch's on the eager model.
TEST_P(TorchScriptParity, VjpMatchesAutograd) {
  const std::string name = GetParam();
  if (!HaveFixture(name)) GTEST_SKIP() << "no fixture " << kFixtures / name;
  std::unique_ptr<Expert> expert;
  ASSERT_TRUE(Create(name, "expert.yaml", &expert).ok());
  ASSERT_TRUE(expert->has_vjp());
  const ExpertSpec& spec = expert->spec();
  const SafetensorsFile ref =
      SafetensorsFile::Read((kFixtures / name / "parity.safetensors").string());
  if (!ref.tensors().count("vjp")) GTEST_SKIP() << "fixture without vjp";
  const int64_t rows = ref.entry("cond").shape[0];
  const auto x_t = ref.floats("x_t"), cot = ref.floats("cotangent"), want = ref.floats("vjp");
  Inputs in;
  MakeInputs(ref, spec, rows, &in);
  std::vector<float> cond(static_cast<size_t>(rows * spec.cond_dim));
  ASSERT_TRUE(expert->Encode(in.batch, cond.data()).ok());
  std::vector<float> level = ref.floats("level");
  if (spec.family == OMNID_FAMILY_DDPM) {
    const auto t = ref.ints("t");
    for (int64_t b = 0; b < rows; ++b) level[size_t(b)] = float(t[size_t(b)]);
  }
  std::vector<float> got(x_t.size());
  const Status st =
      expert->Vjp(rows, x_t.data(), level.data(), cond.data(), cot.data(), got.data());
  ASSERT_TRUE(st.ok()) << st.message();
  const double err = MaxAbsDiff(got.data(), want, got.size());
  std::cout << "[parity] " << name << " vjp max abs err " << err << "\n";
  EXPECT_LT(err, kTolerance);
}

INSTANTIATE_TEST_SUITE_P(Cases, TorchScriptParity,
                         ::testing::Values("state", "rgb", "pointcloud", "bev", "pointcloud_edm",
                                           "rgb_consistency", "state_flow", "lerobot_legacy",
                                           "lerobot_processor"));

// ---- chunks: the shipped lift experts through torchscript and through dp_native
// ------------------

std::string RandomBytes(size_t n, std::mt19937& g) {
  std::string s(n, '\0');
  for (auto& c : s) c = char(g() & 0xff);
  return s;
}

// Two frames of three 84 x 84 views with RGB, depth 0.2-0.5 m (in the lift experts' bounds with
// identity extrinsics), intrinsics, and proprio; random but fixed by `seed`.
v1::PredictRequest Request(const std::string& policy, uint64_t seed) {
  std::mt19937 g{static_cast<uint32_t>(seed)};
  std::uniform_real_distribution<float> depth(0.2f, 0.5f), proprio(-0.1f, 0.1f);
  v1::PredictRequest r;
  r.set_policy(policy);
  r.set_seed(seed);
  for (int step = 0; step < 2; ++step) {
    auto* o = r.add_observations();
    for (int k = 0; k < 4; ++k) o->add_proprio(proprio(g));
    for (const char* cam : {"front", "wrist", "side"}) {
      auto& v = (*o->mutable_views())[cam];
      v.mutable_rgb()->set_encoding(v1::IMAGE_ENCODING_RGB8);
      v.mutable_rgb()->set_width(84);
      v.mutable_rgb()->set_height(84);
      v.mutable_rgb()->set_data(RandomBytes(84 * 84 * 3, g));
      std::vector<float> d(84 * 84);
      for (auto& x : d) x = depth(g);
      v.mutable_depth()->set_encoding(v1::DEPTH_ENCODING_FLOAT32_M);
      v.mutable_depth()->set_width(84);
      v.mutable_depth()->set_height(84);
      v.mutable_depth()->set_data(
          std::string(reinterpret_cast<const char*>(d.data()), d.size() * 4));
      v.mutable_intrinsics()->set_fx(80.0f);
      v.mutable_intrinsics()->set_fy(80.0f);
      v.mutable_intrinsics()->set_cx(41.5f);
      v.mutable_intrinsics()->set_cy(41.5f);
      // A point cloud is in the world frame: its view carries world-from-camera (here identity).
      for (int k = 0; k < 16; ++k) v.add_extrinsics(k % 5 == 0 ? 1.0f : 0.0f);
    }
  }
  return r;
}

// A fixture policy (null after a failed assertion).
std::shared_ptr<Policy> LoadFixturePolicy(const fs::path& yaml) {
  PolicyConfig pc;
  Status s = LoadPolicyConfig(yaml.string(), (kFixtures / "models").string(), &pc);
  EXPECT_TRUE(s.ok()) << s.message();
  std::shared_ptr<Policy> p;
  if (s.ok()) s = Policy::Load(pc, {OMNID_PLUGIN_DIR}, &p);
  EXPECT_TRUE(s.ok()) << s.message();
  return s.ok() ? p : nullptr;
}

class ChunkParity : public ::testing::TestWithParam<std::string> {};

TEST_P(ChunkParity, TorchScriptExportsGiveDpNativesChunks) {
  const std::string name = GetParam();
  const fs::path pol = kFixtures / "policies";
  if (!fs::exists(pol / (name + "_ts.yaml")))
    GTEST_SKIP() << "no " << name
                 << " fixture (shipped lift experts not trained, or torch missing)";
  std::map<std::string, std::shared_ptr<Policy>> policies;
  for (const std::string suffix : {"_dp", "_ts"}) {
    std::shared_ptr<Policy> p = LoadFixturePolicy(pol / (name + suffix + ".yaml"));
    ASSERT_TRUE(p);
    policies[name + suffix] = p;
  }
  Metrics metrics;
  BatchingConfig b;
  b.max_batch = 16;
  Batcher batcher(b, LimitsConfig(), ThreadsConfig(), &metrics);
  auto gen = std::make_shared<Generation>();
  gen->id = 1;
  gen->policies = policies;
  batcher.SetGeneration(gen);

  constexpr int kRequests = 6;
  std::vector<v1::PredictRequest> reqs;
  for (int i = 0; i < kRequests; ++i)
    for (const std::string suffix : {"_dp", "_ts"})
      reqs.push_back(Request(name + suffix, 500 + uint64_t(i)));
  std::vector<v1::PredictResponse> resp(reqs.size());
  std::vector<std::promise<Status>> done(reqs.size());
  for (size_t i = 0; i < reqs.size(); ++i) {
    PredictInput in;
    ToPredictInput(reqs[i], &in);
    v1::PredictResponse* out = &resp[i];
    std::promise<Status>* d = &done[i];
    batcher.Submit(std::move(in), Clock::time_point::max(), nullptr,
                   [out, d](const Status& s, PredictResult&& r) {
                     if (s.ok()) ToPredictResponse(r, out);
                     d->set_value(s);
                   });
  }
  double err = 0, spread = 0;
  for (size_t i = 0; i < reqs.size(); ++i) {
    const Status s = done[i].get_future().get();
    ASSERT_TRUE(s.ok()) << reqs[i].policy() << ": " << s.message();
  }
  for (size_t i = 0; i < reqs.size(); i += 2) {
    ASSERT_EQ(resp[i].actions_size(), resp[i + 1].actions_size());
    ASSERT_GT(resp[i].actions_size(), 0);
    for (int k = 0; k < resp[i].actions_size(); ++k) {
      err = std::max(err, double(std::fabs(resp[i].actions(k) - resp[i + 1].actions(k))));
      if (i >= 2)
        spread = std::max(spread, double(std::fabs(resp[i].actions(k) - resp[0].actions(k))));
    }
  }
  std::cout << "[chunk parity] " << name << ": " << kRequests
            << " requests, max abs difference torchscript vs dp_native " << err
            << " (robot units; chunks of different seeds differ by up to " << spread << ")\n";
  EXPECT_LT(err, kTolerance);
  EXPECT_GT(spread, 1e-3) << "degenerate requests";
}

INSTANTIATE_TEST_SUITE_P(Lift, ChunkParity, ::testing::Values("lift", "lift_cm"));

// ---- refusals -----------------------------------------------------------------------------------

void ExpectRefused(const std::string& yaml, const std::vector<std::string>& words) {
  if (!HaveFixture("state")) GTEST_SKIP() << "no fixture";
  std::unique_ptr<Expert> expert;
  const Status s = Create("state", yaml, &expert);
  ASSERT_FALSE(s.ok()) << yaml;
  for (const auto& w : words) EXPECT_NE(s.message().find(w), std::string::npos) << s.message();
}

// Debian's libtorch is CPU-only: cuda:0 is refused at load, naming the key and the reason. A
// CUDA build on a machine with a GPU loads it instead.
TEST(Refusals, ACudaDeviceIsRefusedNamingTheKeyWhereTheBuildHasNoCuda) {
  if (!HaveFixture("state")) GTEST_SKIP() << "no fixture";
  std::unique_ptr<Expert> expert;
  const Status s = Create("state", "expert_cuda.yaml", &expert);
  if (s.ok()) GTEST_SKIP() << "this libtorch has CUDA and sees a GPU: cuda:0 loads";
  EXPECT_NE(s.message().find("'device'"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("CUDA"), std::string::npos) << s.message();
}

TEST(Refusals, AnUnknownDeviceIsNamed) {
  ExpectRefused("expert_bad_device.yaml", {"'device'", "gpu0"});
}

TEST(Refusals, AMissingModuleIsNamed) {
  ExpectRefused("expert_no_module.yaml", {"'module'", "missing.pt"});
}

TEST(Refusals, AModuleThatDisagreesWithExpertYamlIsRefusedAtLoad) {
  ExpectRefused("expert_wrong_cond.yaml", {"'module'", "dry run"});
  ExpectRefused("expert_wrong_action_dim.yaml", {"'module'", "dry run"});
}

TEST(Refusals, AWrongInputIsInvalidArgumentNamingIt) {
  if (!HaveFixture("rgb")) GTEST_SKIP() << "no fixture";
  std::unique_ptr<Expert> expert;
  ASSERT_TRUE(Create("rgb", "expert.yaml", &expert).ok());
  const SafetensorsFile ref =
      SafetensorsFile::Read((kFixtures / "rgb" / "parity.safetensors").string());
  Inputs in;
  MakeInputs(ref, expert->spec(), 1, &in);
  std::vector<float> cond(size_t(expert->spec().cond_dim));
  const std::string name = in.tensors[0].name;
  in.tensors[0].dtype = OMNID_DTYPE_F32;  // an image passed as float
  Status s = expert->Encode(in.batch, cond.data());
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << s.message();
  EXPECT_NE(s.message().find(name), std::string::npos) << s.message();
  in.tensors[0].dtype = OMNID_DTYPE_U8;
  in.tensors[0].shape[1] = 1;  // one observation step instead of n_obs_steps
  s = expert->Encode(in.batch, cond.data());
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << s.message();
  EXPECT_NE(s.message().find(name), std::string::npos) << s.message();
}

}  // namespace
}  // namespace omnid
