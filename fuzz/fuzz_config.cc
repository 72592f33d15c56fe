// The YAML loaders from bytes: the first byte picks server.yaml, a policy, an experiment or a
// tokens file; the rest is the file. Every malformed file must come back as an error naming the
// key, never a crash or an uncaught exception.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "config/server_config.h"
#include "experiment/experiment.h"
#include "service/auth.h"

namespace {

std::string path;

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  path = "/tmp/omnid-fuzz-config-" + std::to_string(::getpid()) + ".yaml";
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* bytes, size_t size) {
  if (size < 1) return 0;
  {
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(bytes + 1), std::streamsize(size - 1));
  }
  switch (bytes[0] % 4) {
    case 0: {
      omnid::ServerConfig c;
      (void)omnid::LoadServerConfig(path, &c);
      break;
    }
    case 1: {
      omnid::PolicyConfig c;
      (void)omnid::LoadPolicyConfig(path, OMNID_TEST_DATA_DIR "/models", &c);
      break;
    }
    case 2: {
      omnid::ExperimentConfig c;
      (void)omnid::LoadExperimentConfig(path, &c);
      break;
    }
    default: {
      std::vector<omnid::TokenEntry> tokens;
      (void)omnid::LoadTokens(path, &tokens);
      break;
    }
  }
  return 0;
}
