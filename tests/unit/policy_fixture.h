// Loads test policies from tests/data with the built plugins.
#pragma once

#include <gtest/gtest.h>

#include "config/server_config.h"
#include "engine/batcher.h"
#include "engine/generation.h"
#include "engine/policy.h"
#include "service/mapping.h"
#include "test_paths.h"

namespace omnid::test {

inline Status LoadTestPolicy(const std::string& file, std::shared_ptr<Policy>* out) {
  PolicyConfig pc;
  if (Status s = LoadPolicyConfig(DataDir() + "/" + file, DataDir() + "/models", &pc); !s.ok())
    return s;
  return Policy::Load(pc, PluginDirs(), out);
}

inline std::shared_ptr<Policy> MustLoad(const std::string& file) {
  std::shared_ptr<Policy> p;
  Status s = LoadTestPolicy(file, &p);
  EXPECT_TRUE(s.ok()) << s.message();
  return p;
}

inline std::shared_ptr<const Generation> MakeGeneration(
    std::map<std::string, std::shared_ptr<Policy>> policies, uint64_t id = 1) {
  auto g = std::make_shared<Generation>();
  g->id = id;
  g->policies = std::move(policies);
  return g;
}

// Submits a proto request the way PolicyService does; `request` and `response` must outlive `done`.
inline void SubmitProto(Batcher& b, const v1::PredictRequest& request,
                        v1::PredictResponse* response, Clock::time_point deadline,
                        CancelledFn cancelled, std::function<void(const Status&)> done) {
  PredictInput in;
  ToPredictInput(request, &in);
  b.Submit(std::move(in), deadline, std::move(cancelled),
           [response, done](const Status& s, PredictResult&& r) {
             if (s.ok()) ToPredictResponse(r, response);
             done(s);
           });
}

}  // namespace omnid::test
