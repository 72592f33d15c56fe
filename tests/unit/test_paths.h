// Paths the unit tests use, from the build (compile definitions).
#pragma once

#include <string>
#include <vector>

namespace omnid::test {
inline std::string PluginDir() {
  return OMNID_PLUGIN_DIR;
}
inline std::string TestPluginDir() {
  return OMNID_TEST_PLUGIN_DIR;
}
inline std::string DataDir() {
  return OMNID_TEST_DATA_DIR;
}
inline std::vector<std::string> PluginDirs() {
  return {PluginDir(), TestPluginDir()};
}
}  // namespace omnid::test
