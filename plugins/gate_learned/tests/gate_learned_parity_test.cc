// gate_learned against the PyTorch reference (omnid_train.gate's load_gate): the same random gate
// and conditions give the same weights to 1e-5, with every pattern of dropped (NULL) experts, with
// the policy listing the experts in another order, and whatever the batch. The plugin is opened
// through the server's loader. Fixtures come from make_gate_fixtures.py (a CTest fixture); without
// them (no torch) the tests skip.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>
#include <numeric>
#include <string>
#include <thread>
#include <vector>

#include "omnid_safetensors.hpp"
#include "plugin/plugin_library.h"

namespace {

namespace fs = std::filesystem;
using omnid::sdk::SafetensorsFile;

constexpr double kTolerance = 1e-5;
const std::string kPlugin = std::string(OMNID_PLUGIN_DIR) + "/libomnid_gate_learned.so";
const std::vector<std::string> kNames = {"alpha", "beta", "gamma"};

fs::path CaseDir(const std::string& name) {
  return fs::path(GATE_LEARNED_FIXTURE_DIR) / name;
}

struct Instance {
  std::shared_ptr<omnid::PluginLibrary> lib;
  void* gate = nullptr;
  std::string error;
  ~Instance() {
    if (gate != nullptr) lib->table().gate->destroy(gate);
  }
};

// Creates the gate for a policy whose experts are `order` (indices into kNames) with these cond
// dims.
std::unique_ptr<Instance> Create(const std::string& name, const std::vector<int>& order,
                                 const std::vector<int32_t>& cond_dims,
                                 const char* modality = "state") {
  auto in = std::make_unique<Instance>();
  const omnid::Status s = omnid::PluginLibrary::Open(kPlugin, &in->lib);
  EXPECT_TRUE(s.ok()) << s.message();
  if (!s.ok()) return nullptr;
  EXPECT_EQ(in->lib->table().kind, OMNID_PLUGIN_GATE);
  EXPECT_EQ(in->lib->table().thread_safe, 1);
  const std::string cfg = (CaseDir(name) / "gate.yaml").string(), dir = CaseDir(name).string();
  std::vector<const char*> names, modalities;
  std::vector<int32_t> dims;
  for (int i : order) {
    names.push_back(kNames[size_t(i)].c_str());
    modalities.push_back(modality);
    dims.push_back(cond_dims[size_t(i)]);
  }
  omnid_create_args args{};
  args.config_path = cfg.c_str();
  args.model_dir = dir.c_str();
  args.n_experts = int32_t(order.size());
  args.expert_names = names.data();
  args.expert_modalities = modalities.data();
  args.expert_cond_dims = dims.data();
  args.n_obs_steps = 2;
  char buf[1024] = {0};
  omnid_error err{buf, sizeof(buf)};
  if (in->lib->table().gate->create(&args, &in->gate, &err) != OMNID_OK) {
    in->gate = nullptr;
    in->error = buf;
  }
  return in;
}

// Runs the gate on `rows` rows with the `dropped` experts' conditions missing (policy order
// `order`) and checks the weights against `want` (gate order); returns the largest difference.
template <typename G>
double CheckWeights(const G& g, const std::vector<int>& order,
                    const std::vector<std::vector<float>>& conds, const std::vector<bool>& dropped,
                    const std::vector<float>& want, int64_t rows, const std::string& what) {
  const int E = int(order.size());
  char buf[256];
  omnid_error err{buf, sizeof(buf)};
  std::vector<const float*> ptrs;
  for (int i : order) ptrs.push_back(dropped[size_t(i)] ? nullptr : conds[size_t(i)].data());
  omnid_observation_batch obs{};
  obs.batch = rows;
  obs.n_steps = 2;
  std::vector<float> out(size_t(rows * E), -1.0f);
  EXPECT_EQ(g.lib->table().gate->weights(g.gate, &obs, ptrs.data(), out.data(), &err), OMNID_OK)
      << buf;
  double worst = 0;
  for (int64_t b = 0; b < rows; ++b) {
    double sum = 0;
    for (int p = 0; p < E; ++p) {
      const int i = order[size_t(p)];
      const float got = out[size_t(b * E + p)];
      const double diff = std::fabs(double(got) - double(want[size_t(b * E + i)]));
      worst = std::max(worst, diff);
      EXPECT_LT(diff, kTolerance) << what << " row " << b << " expert " << kNames[size_t(i)];
      if (dropped[size_t(i)]) {
        EXPECT_EQ(got, 0.0f);
      }
      EXPECT_GE(got, 0.0f);
      sum += got;
    }
    EXPECT_NEAR(sum, 1.0, 1e-5);
  }
  return worst;
}

class Parity : public ::testing::TestWithParam<std::string> {};

TEST_P(Parity, WeightsMatchTheReferenceForEveryDropPattern) {
  const std::string name = GetParam();
  if (!fs::exists(CaseDir(name) / "parity.safetensors"))
    GTEST_SKIP() << "no fixture " << CaseDir(name) << " (torch missing?)";
  const SafetensorsFile ref =
      SafetensorsFile::Read((CaseDir(name) / "parity.safetensors").string());
  const auto cd64 = ref.ints("cond_dims");
  const std::vector<int32_t> cond_dims(cd64.begin(), cd64.end());
  const int E = int(cond_dims.size());
  std::vector<std::vector<float>> conds;
  for (int i = 0; i < E; ++i) conds.push_back(ref.floats("cond." + std::to_string(i)));
  const int64_t B = ref.entry("cond.0").shape[0];

  // The policy in the gate's order, and reversed.
  for (const std::vector<int>& order : {std::vector<int>{0, 1, 2}, std::vector<int>{2, 0, 1}}) {
    auto g = Create(name, order, cond_dims);
    ASSERT_TRUE(g && g->gate) << (g ? g->error : "");
    omnid_gate_info info{};
    char buf[256];
    omnid_error err{buf, sizeof(buf)};
    ASSERT_EQ(g->lib->table().gate->describe(g->gate, &info, &err), OMNID_OK);
    EXPECT_EQ(info.n_inputs, 0);
    EXPECT_EQ(info.needs_conditions, 1);
    double worst = 0;
    int patterns = 0;
    for (const auto& [key, entry] : ref.tensors()) {
      if (key.rfind("weights.", 0) != 0) continue;
      const std::string drop = key.substr(8);
      std::vector<bool> dropped(size_t(E), false);
      if (drop != "none") {
        for (char c : drop) {
          if (c != '_') dropped[size_t(c - '0')] = true;
        }
      }
      const auto want = ref.floats(key);
      for (int64_t rows : {B, int64_t(1)})
        worst = std::max(
            worst, CheckWeights(*g, order, conds, dropped, want, rows, name + " drop " + drop));
      ++patterns;
    }
    EXPECT_EQ(patterns, 7);
    std::cout << "[parity] gate_learned " << name << " (policy order " << order[0] << order[1]
              << order[2] << "): max abs err " << worst << " over " << patterns
              << " drop patterns\n";
    RecordProperty("max_abs_err_" + std::to_string(order[0]), std::to_string(worst));
  }
}

INSTANTIATE_TEST_SUITE_P(Gates, Parity, ::testing::Values("mlp", "linear", "wide"),
                         [](const ::testing::TestParamInfo<std::string>& p) { return p.param; });

// The plugin declares itself thread-safe: concurrent calls on one instance give the same weights.
TEST(ThreadSafety, ConcurrentCallsOnOneInstanceAgree) {
  if (!fs::exists(CaseDir("wide") / "parity.safetensors")) GTEST_SKIP() << "no fixture";
  const SafetensorsFile ref =
      SafetensorsFile::Read((CaseDir("wide") / "parity.safetensors").string());
  const auto cd64 = ref.ints("cond_dims");
  const std::vector<int32_t> cond_dims(cd64.begin(), cd64.end());
  std::vector<std::vector<float>> conds;
  for (int i = 0; i < 3; ++i) conds.push_back(ref.floats("cond." + std::to_string(i)));
  const auto want = ref.floats("weights.none");
  const int64_t B = ref.entry("cond.0").shape[0];
  auto g = Create("wide", {0, 1, 2}, cond_dims);
  ASSERT_TRUE(g && g->gate) << (g ? g->error : "");
  const std::vector<const float*> ptrs{conds[0].data(), conds[1].data(), conds[2].data()};
  std::vector<double> worst(8, 0.0);
  std::vector<int> failures(8, 0);
  std::vector<std::thread> threads;
  for (size_t k = 0; k < worst.size(); ++k) {
    threads.emplace_back([&, k] {
      char buf[256];
      omnid_error err{buf, sizeof(buf)};
      omnid_observation_batch obs{};
      obs.batch = B;
      obs.n_steps = 2;
      std::vector<float> out(size_t(B * 3));
      for (int it = 0; it < 200; ++it) {
        if (g->lib->table().gate->weights(g->gate, &obs, ptrs.data(), out.data(), &err) != OMNID_OK)
          ++failures[k];
        for (size_t i = 0; i < out.size(); ++i)
          worst[k] = std::max(worst[k], double(std::fabs(out[i] - want[i])));
      }
    });
  }
  for (auto& t : threads) t.join();
  for (size_t k = 0; k < worst.size(); ++k) {
    EXPECT_EQ(failures[k], 0);
    EXPECT_LT(worst[k], kTolerance);
  }
}

TEST(Create, RefusesAPolicyWhoseExpertsDoNotMatch) {
  if (!fs::exists(CaseDir("mlp") / "gate.yaml")) GTEST_SKIP() << "no fixture";
  // dims of the mlp case: features 5, 7, 3.
  auto ok = Create("mlp", {0, 1, 2}, {5, 7, 3});
  EXPECT_TRUE(ok && ok->gate) << (ok ? ok->error : "");
  auto small = Create("mlp", {0, 1, 2}, {5, 6, 3});
  ASSERT_TRUE(small);
  EXPECT_EQ(small->gate, nullptr);
  EXPECT_NE(small->error.find("feature_dim 7"), std::string::npos) << small->error;
  auto two = Create("mlp", {0, 1}, {5, 7, 3});
  ASSERT_TRUE(two);
  EXPECT_EQ(two->gate, nullptr);
  EXPECT_NE(two->error.find("3 experts"), std::string::npos) << two->error;
}

TEST(Create, RefusesAnotherModalityThanInTraining) {
  if (!fs::exists(CaseDir("mlp") / "gate.yaml")) GTEST_SKIP() << "no fixture";
  auto in = Create("mlp", {0, 1, 2}, {5, 7, 3}, "rgb");
  ASSERT_TRUE(in);
  EXPECT_EQ(in->gate, nullptr);
  EXPECT_NE(in->error.find("was a state expert in training, the policy's is rgb"),
            std::string::npos)
      << in->error;
}

TEST(Create, RefusesAnExpertNameThePolicyLacks) {
  if (!fs::exists(CaseDir("mlp") / "gate.yaml")) GTEST_SKIP() << "no fixture";
  auto in = std::make_unique<Instance>();
  ASSERT_TRUE(omnid::PluginLibrary::Open(kPlugin, &in->lib).ok());
  const std::string cfg = (CaseDir("mlp") / "gate.yaml").string(), dir = CaseDir("mlp").string();
  const char* names[] = {"alpha", "beta", "delta"};
  const char* mods[] = {"state", "state", "state"};
  const int32_t dims[] = {9, 7, 13};
  omnid_create_args args{};
  args.config_path = cfg.c_str();
  args.model_dir = dir.c_str();
  args.n_experts = 3;
  args.expert_names = names;
  args.expert_modalities = mods;
  args.expert_cond_dims = dims;
  char buf[512] = {0};
  omnid_error err{buf, sizeof(buf)};
  EXPECT_NE(in->lib->table().gate->create(&args, &in->gate, &err), OMNID_OK);
  in->gate = nullptr;
  EXPECT_NE(std::string(buf).find("'gamma' is not in the policy"), std::string::npos) << buf;
}

}  // namespace
