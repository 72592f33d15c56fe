// Helpers shared by the dp_native test files: the plugin builds, the fixtures
// make_parity_fixtures.py writes, and copies of them with a changed expert.yaml.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <string>

#include "isa_dispatch.h"
#include "plugin/plugin_library.h"

namespace omnid {

namespace fs = std::filesystem;

inline const std::string kFront = std::string(OMNID_PLUGIN_DIR) + "/libomnid_dp_native.so";
inline const std::string kV3 =
    std::string(OMNID_PLUGIN_DIR) + "/dp_native/libomnid_dp_native_x86_64_v3.so";
inline const std::string kV4 =
    std::string(OMNID_PLUGIN_DIR) + "/dp_native/libomnid_dp_native_x86_64_v4.so";

// The library the server loads (CTest runs these with OMNID_DP_NATIVE_ISA=baseline, so that it
// keeps its own baseline code) or, for "x86-64-v3" / "x86-64-v4", that build directly.
inline std::shared_ptr<PluginLibrary> OpenPlugin(const std::string& variant = "front") {
  std::shared_ptr<PluginLibrary> lib;
  const std::string& path = variant == "front" ? kFront : variant == "x86-64-v3" ? kV3 : kV4;
  const Status s = PluginLibrary::Open(path, &lib);
  EXPECT_TRUE(s.ok()) << s.message();
  return lib;
}

inline bool HaveVariant(const std::string& variant) {
  if (variant == "x86-64-v3") return dp_native::cpu_has_v3() && fs::exists(kV3);
  if (variant == "x86-64-v4") return dp_native::cpu_has_v4() && fs::exists(kV4);
  return true;
}

inline fs::path FixtureDir(const std::string& name) {
  return fs::path(DP_NATIVE_FIXTURE_DIR) / name;
}

inline bool HaveFixture(const std::string& name) {
  return fs::exists(FixtureDir(name) / "parity.safetensors");
}

// A copy of fixture `name`'s folder whose expert.yaml has `line` added under `section` (or at the
// top level when section is empty).
inline fs::path FixtureWith(const std::string& name, const std::string& section,
                            const std::string& line) {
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

}  // namespace omnid
