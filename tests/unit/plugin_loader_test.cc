#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "plugin/expert.h"
#include "plugin/plugin_library.h"
#include "test_paths.h"

namespace omnid {
namespace {

using test::DataDir;
using test::PluginDir;
using test::TestPluginDir;

TEST(PluginLibrary, OpensTheGaussianReferencePlugin) {
  std::shared_ptr<PluginLibrary> lib;
  ASSERT_TRUE(PluginLibrary::Open(PluginDir() + "/libomnid_gaussian.so", &lib).ok());
  EXPECT_EQ(lib->table().kind, OMNID_PLUGIN_EXPERT);
  EXPECT_STREQ(lib->table().name, "gaussian");
  EXPECT_EQ(lib->table().abi_major, uint32_t(OMNID_ABI_MAJOR));
}

TEST(PluginLibrary, RefusesAnotherMajorVersionNamingFileAndBothVersions) {
  const std::string path = TestPluginDir() + "/libomnid_abi_major_mismatch.so";
  std::shared_ptr<PluginLibrary> lib;
  Status s = PluginLibrary::Open(path, &lib);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find(path), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("ABI major version mismatch"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("plugin ABI " + std::to_string(OMNID_ABI_MAJOR + 1) + ".0"),
            std::string::npos)
      << s.message();
  EXPECT_NE(s.message().find("server ABI " + std::to_string(OMNID_ABI_MAJOR) + "."),
            std::string::npos)
      << s.message();
  EXPECT_EQ(lib, nullptr);
}

TEST(PluginLibrary, RefusesANewerMinorVersion) {
  std::shared_ptr<PluginLibrary> lib;
  Status s = PluginLibrary::Open(TestPluginDir() + "/libomnid_abi_minor_newer.so", &lib);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("newer ABI minor version"), std::string::npos) << s.message();
}

TEST(PluginLibrary, RefusesALibraryWithoutTheEntrySymbol) {
  const std::string path = TestPluginDir() + "/libomnid_no_entry.so";
  std::shared_ptr<PluginLibrary> lib;
  Status s = PluginLibrary::Open(path, &lib);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find(path), std::string::npos);
  EXPECT_NE(s.message().find("missing entry symbol omnid_plugin_entry"), std::string::npos)
      << s.message();
}

TEST(PluginLibrary, RefusesAFileThatIsNotALibrary) {
  std::shared_ptr<PluginLibrary> lib;
  Status s = PluginLibrary::Open(DataDir() + "/models/ga/expert.yaml", &lib);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("cannot open"), std::string::npos) << s.message();
}

TEST(FindPlugin, NamesTheFoldersSearched) {
  std::string path;
  Status s = FindPlugin("nonexistent", {"/nowhere/a", "/nowhere/b"}, &path);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(
      s.message().find("libomnid_nonexistent.so not found in plugin_dirs [/nowhere/a, /nowhere/b]"),
      std::string::npos)
      << s.message();
}

TEST(Expert, CreateFailureCarriesThePluginsMessage) {
  std::shared_ptr<PluginLibrary> lib;
  ASSERT_TRUE(PluginLibrary::Open(PluginDir() + "/libomnid_gaussian.so", &lib).ok());
  std::unique_ptr<Expert> e;
  Status s = Expert::Create("gbad", lib, DataDir() + "/models/gbad/expert.yaml", &e);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("failed to create"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("missing key 'std'"), std::string::npos) << s.message();
}

TEST(Expert, DescribesWhatTheYamlSays) {
  std::shared_ptr<PluginLibrary> lib;
  ASSERT_TRUE(PluginLibrary::Open(PluginDir() + "/libomnid_gaussian.so", &lib).ok());
  std::unique_ptr<Expert> e;
  ASSERT_TRUE(Expert::Create("ga", lib, DataDir() + "/models/ga/expert.yaml", &e).ok());
  const ExpertSpec& s = e->spec();
  EXPECT_EQ(s.action_dim, 2);
  EXPECT_EQ(s.horizon, 8);
  EXPECT_EQ(s.n_obs_steps, 2);
  EXPECT_EQ(s.n_action_steps, 4);
  EXPECT_EQ(s.schedule.num_train_timesteps, 100);
  EXPECT_EQ(s.schedule.beta_schedule, OMNID_BETA_SQUAREDCOS_CAP_V2);
  ASSERT_EQ(s.inputs.size(), 1u);
  EXPECT_EQ(s.inputs[0].kind, OMNID_INPUT_PROPRIO);
  EXPECT_EQ(s.inputs[0].length, 4);
}

}  // namespace
}  // namespace omnid

namespace omnid {
namespace {

TEST(Expert, AnUnknownKeyInExpertYamlIsInvalidArgumentWithTheNearestKey) {
  std::shared_ptr<PluginLibrary> lib;
  ASSERT_TRUE(PluginLibrary::Open(PluginDir() + "/libomnid_gaussian.so", &lib).ok());
  const std::string dir = ::testing::TempDir() + "omnid_gaussian_typo";
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/expert.yaml")
      << "plugin: gaussian\nstate_dim: 4\naction_dim: 2\nhorizon: 8\nn_obs_steps: 2\nmean: 0\n"
         "std: 0.1\nschedule: {num_train_timesteps: 100, beta_shedule: linear}\n";
  std::unique_ptr<Expert> e;
  const Status s = Expert::Create("typo", lib, dir + "/expert.yaml", &e);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << s.message();
  EXPECT_NE(s.message().find("unknown key 'schedule.beta_shedule' (did you mean 'beta_schedule'?)"),
            std::string::npos)
      << s.message();
}

}  // namespace
}  // namespace omnid
