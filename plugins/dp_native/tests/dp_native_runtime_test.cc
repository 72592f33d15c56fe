// dp_native beyond parity: expert.yaml keys, BF16 weights and kernels, and the process-wide
// thread pool shared by every expert.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "bf16_gemm.h"
#include "dp_native_test_util.h"
#include "omnid_plugin.hpp"
#include "omnid_safetensors.hpp"
#include "parity_inputs.h"
#include "plugin/expert.h"

namespace omnid {
namespace {

using omnid::sdk::SafetensorsFile;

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
