#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "policy_fixture.h"

namespace omnid {
namespace {

using test::DataDir;
using test::LoadTestPolicy;

std::string WriteTemp(const std::string& name, const std::string& text) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("omnid_config_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto path = dir / name;
  std::ofstream(path) << text;
  return path.string();
}

TEST(ServerConfig, ResolvesPathsAgainstTheFilesFolder) {
  const std::string file =
      WriteTemp("ok.yaml", "listen: 127.0.0.1:1\nmodel_repository: " + DataDir() +
                               "/models\nplugin_dirs: [plugins]\npolicies: [" + DataDir() +
                               "/policies/gab.yaml]\nbatching: {max_batch: 8}\n");
  ServerConfig c;
  Status s = LoadServerConfig(file, &c);
  ASSERT_TRUE(s.ok()) << s.message();
  EXPECT_EQ(c.listen, "127.0.0.1:1");
  EXPECT_EQ(c.plugin_dirs[0], (std::filesystem::path(file).parent_path() / "plugins").string());
  EXPECT_EQ(c.batching.max_batch, 8);
  ASSERT_EQ(c.policies.size(), 1u);
  EXPECT_EQ(c.policies[0].name, "gab");
  EXPECT_EQ(c.policies[0].experts[1].config_path, DataDir() + "/models/gb/expert.yaml");
}

TEST(ServerConfig, ListensOnLoopbackUnlessTold) {
  const std::string file =
      WriteTemp("quiet.yaml", "model_repository: " + DataDir() + "/models\npolicies: [" +
                                  DataDir() + "/policies/gab.yaml]\n");
  ServerConfig c;
  Status s = LoadServerConfig(file, &c);
  ASSERT_TRUE(s.ok()) << s.message();
  EXPECT_EQ(c.listen, "127.0.0.1:50051");
  EXPECT_EQ(c.metrics_listen, "127.0.0.1:9464");
  EXPECT_TRUE(c.outcomes.path.empty());  // no file unless one is named
}

TEST(ServerConfig, BadValueNamesFileKeyAndExpectation) {
  const std::string file = WriteTemp(
      "bad.yaml", "model_repository: " + DataDir() + "/models\nbatching: {max_batch: lots}\n");
  ServerConfig c;
  Status s = LoadServerConfig(file, &c);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.message(), file + ": key 'batching.max_batch': expected an integer, got 'lots'");
}

TEST(ServerConfig, ThreadsOfEveryStage) {
  const std::string base = "model_repository: " + DataDir() + "/models\n";
  ServerConfig c;
  ASSERT_TRUE(LoadServerConfig(WriteTemp("t0.yaml", base), &c).ok());
  EXPECT_EQ(c.threads.preprocess, 2);
  EXPECT_EQ(c.threads.encode, 1);
  EXPECT_EQ(c.threads.engine, 1);
  ASSERT_TRUE(
      LoadServerConfig(
          WriteTemp("t1.yaml", base + "threads: {preprocess: 3, encode: 0, engine: 4}\n"), &c)
          .ok());
  EXPECT_EQ(c.threads.preprocess, 3);
  EXPECT_EQ(c.threads.encode, 0);
  EXPECT_EQ(c.threads.engine, 4);
  const std::string file = WriteTemp("t2.yaml", base + "threads: {engine: 0}\n");
  Status s = LoadServerConfig(file, &c);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("key 'threads.engine'"), std::string::npos) << s.message();
}

TEST(ServerConfig, UnknownKeyIsRefused) {
  const std::string file =
      WriteTemp("typo.yaml", "model_repository: " + DataDir() + "/models\nbatchin: {}\n");
  ServerConfig c;
  Status s = LoadServerConfig(file, &c);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("unknown key 'batchin' (did you mean 'batching'?)"), std::string::npos)
      << s.message();
}

// Found by fuzz_config: a key that is itself a mapping ("? {a: b}") threw out of the loader (a
// crash at startup, or on SIGHUP of a serving replica). Now an error naming the place.
TEST(ServerConfig, AKeyThatIsNotAStringIsRefused) {
  const std::string file = WriteTemp("complex_key.yaml", "? {a: b}\n: 1\n");
  ServerConfig c;
  Status s = LoadServerConfig(file, &c);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("expected string keys, got a mapping"), std::string::npos)
      << s.message();
  PolicyConfig p;
  const std::string policy =
      WriteTemp("complex_profile.yaml", "name: x\nexperts: [ga]\nprofiles: {? [a]: {ga: 1}}\n");
  s = LoadPolicyConfig(policy, DataDir() + "/models", &p);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("key 'profiles': expected string keys"), std::string::npos)
      << s.message();
}

TEST(ServerConfig, MissingModelRepositoryIsNamed) {
  const std::string file = WriteTemp("norepo.yaml", "model_repository: does/not/exist\n");
  ServerConfig c;
  Status s = LoadServerConfig(file, &c);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("key 'model_repository'"), std::string::npos) << s.message();
}

TEST(ServerConfig, InvalidYamlIsReported) {
  const std::string file = WriteTemp("broken.yaml", "listen: [unclosed\n");
  ServerConfig c;
  Status s = LoadServerConfig(file, &c);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("not valid YAML"), std::string::npos) << s.message();
}

TEST(PolicyConfig, WeightForUnknownExpertNamesTheKey) {
  std::shared_ptr<Policy> p;
  Status s = LoadTestPolicy("bad/unknown_weight.yaml", &p);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("key 'weights.gz': no expert named 'gz'"), std::string::npos)
      << s.message();
}

// Found by fuzz_config: a name longer than the OS allows made std::filesystem
// throw out of the loader instead of failing with the key that named it.
TEST(PolicyConfig, ExpertNameTooLongForTheFilesystemNamesTheKey) {
  const std::string name(5000, 'x');
  const std::string file =
      WriteTemp("long_name.yaml", "name: p\nexperts: [" + name + "]\ngates: [" + name + "]\n");
  PolicyConfig c;
  Status s = LoadPolicyConfig(file, DataDir() + "/models", &c);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("key 'experts[0]'"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("does not exist"), std::string::npos) << s.message();
}

TEST(PolicyConfig, UnknownSamplerKind) {
  std::shared_ptr<Policy> p;
  Status s = LoadTestPolicy("bad/bad_sampler.yaml", &p);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(
      s.message().find(
          "key 'sampler.kind': expected ddpm or ddim (or edm, consistency, flow), got 'euler'"),
      std::string::npos)
      << s.message();
}

TEST(Policy, RefusesExpertsWithDifferentHorizons) {
  std::shared_ptr<Policy> p;
  Status s = LoadTestPolicy("bad/horizon_mismatch.yaml", &p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.message(),
            "policy 'horizon_mismatch': experts 'ga' and 'gh16' disagree on horizon (8 vs 16)");
}

TEST(Policy, RefusesExpertsWithDifferentSchedules) {
  std::shared_ptr<Policy> p;
  Status s = LoadTestPolicy("bad/schedule_mismatch.yaml", &p);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("disagree on schedule beta_schedule (squaredcos_cap_v2 vs linear)"),
            std::string::npos)
      << s.message();
}

TEST(Policy, RefusesAPluginOfAnotherAbi) {
  std::shared_ptr<Policy> p;
  Status s = LoadTestPolicy("bad/future_plugin.yaml", &p);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("ABI major version mismatch"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("libomnid_abi_major_mismatch.so"), std::string::npos) << s.message();
}

TEST(Policy, DescribesSharedShapesAndDefaults) {
  auto p = test::MustLoad("policies/gcam.yaml");
  const v1::PolicyDescription d = Describe(*p);
  EXPECT_EQ(d.action_dim(), 2u);
  EXPECT_EQ(d.horizon(), 8u);
  EXPECT_EQ(d.n_obs_steps(), 2u);
  EXPECT_EQ(d.proprio_dim(), 4u);
  ASSERT_EQ(d.cameras_size(), 1);
  EXPECT_EQ(d.cameras(0).name(), "front");
  EXPECT_EQ(d.cameras(0).width(), 84u);
  EXPECT_EQ(d.experts(1).modality(), "rgb");
  EXPECT_EQ(d.sampler().kind(), "ddim");
}

}  // namespace
}  // namespace omnid
