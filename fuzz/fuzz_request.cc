// The request path from bytes: a PredictRequest parsed from the wire, mapped to the engine's input
// and planned against real policies (the test data's gaussian experts and sensor-health gate, and
// the shipped lift policies with their dp_native experts and learned gate): string and size
// limits, composition, sampler, weights, every observation decoded (raw, PNG, JPEG, 16-bit PNG
// depth, raw and PNG masks) and each expert's and gate's inputs prepared. Anything may be refused;
// nothing may crash, leak or read out of bounds.
#include <google/protobuf/stubs/logging.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>

#include "config/server_config.h"
#include "engine/generation.h"
#include "engine/planner.h"
#include "engine/policy.h"
#include "omnid/v1/policy.pb.h"
#include "service/mapping.h"

namespace {

std::shared_ptr<const omnid::Generation> generation;
omnid::LimitsConfig limits;

void Load(const std::string& file, const std::string& models, omnid::Generation* g) {
  omnid::PolicyConfig pc;
  std::shared_ptr<omnid::Policy> p;
  omnid::Status s = omnid::LoadPolicyConfig(file, models, &pc);
  if (s.ok()) s = omnid::Policy::Load(pc, {OMNID_PLUGIN_DIR, OMNID_TEST_PLUGIN_DIR}, &p);
  if (!s.ok()) {
    std::fprintf(stderr, "fuzz_request: %s: %s\n", file.c_str(), s.message().c_str());
    std::abort();
  }
  g->policies[pc.name] = p;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  google::protobuf::SetLogHandler(nullptr);  // (invalid UTF-8 in a string field is logged)
  auto g = std::make_shared<omnid::Generation>();
  g->id = 1;
  const std::string data = OMNID_TEST_DATA_DIR, config = OMNID_CONFIG_DIR;
  for (const char* p : {"gab", "gcam", "gs", "gv", "health"})
    Load(data + "/policies/" + p + ".yaml", data + "/models", g.get());
  for (const char* p : {"lift", "lift_gated"})
    Load(config + "/policies/" + p + ".yaml", config + "/models", g.get());
  generation = g;
  limits.max_request_pixels = 1 << 20;  // small budgets keep each execution cheap
  limits.max_image_side = 1024;
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* bytes, size_t size) {
  omnid::v1::PredictRequest request;
  if (!request.ParseFromArray(bytes, int(size))) return 0;
  omnid::PredictInput in;
  omnid::ToPredictInput(request, &in);
  in.size_bytes = int64_t(size);
  omnid::Plan plan;
  (void)omnid::MakePlan(in, generation, limits, &plan);
  return 0;
}
