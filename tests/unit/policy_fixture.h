// Loads test policies from tests/data with the built plugins.
#pragma once

#include <gtest/gtest.h>

#include "config/server_config.h"
#include "engine/policy.h"
#include "test_paths.h"

namespace omnid::test {

inline Status LoadTestPolicy(const std::string& file, std::shared_ptr<Policy>* out) {
  PolicyConfig pc;
  if (Status s = LoadPolicyConfig(DataDir() + "/" + file, DataDir() + "/models", &pc); !s.ok()) return s;
  return Policy::Load(pc, PluginDirs(), out);
}

inline std::shared_ptr<Policy> MustLoad(const std::string& file) {
  std::shared_ptr<Policy> p;
  Status s = LoadTestPolicy(file, &p);
  EXPECT_TRUE(s.ok()) << s.message();
  return p;
}

}  // namespace omnid::test
