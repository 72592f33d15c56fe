// PolicyService: the omnid.v1.PolicyService gRPC front end on the callback API. Reactors only
// move messages (service/mapping.h turns them into the engine's types and back); all compute runs
// on the Batcher's threads, so no gRPC thread ever waits.
#pragma once

#include <grpcpp/grpcpp.h>

#include <functional>

#include "engine/batcher.h"
#include "experiment/experiment_types.h"
#include "omnid/v1/policy.grpc.pb.h"
#include "service/auth.h"
#include "service/session_registry.h"

namespace omnid {

grpc::Status ToGrpc(const Status& s);

// The A/B layer plugs in here (ReportOutcome, GetExperiment); without it both are UNIMPLEMENTED.
struct ExperimentHandlers {
  // Answers through `done` (possibly on another thread: the durable write runs off the gRPC
  // threads).
  std::function<void(OutcomeReport, std::function<void(Status, const OutcomeAck&)> done)> report;
  std::function<Status(const std::string& name, ExperimentSummary*)> get;
  // Called with each answered request under an arm: its total latency.
  std::function<void(const std::string& experiment, const std::string& arm, double ms)> latency;
};

// Reloads the configuration off the gRPC threads; done(status, generation now serving).
// Reloads the configuration for `who` (logged), then calls done with the result and generation.
using ReloadFn =
    std::function<void(const std::string& who, std::function<void(const Status&, uint64_t)> done)>;

class PolicyService final : public v1::PolicyService::CallbackService {
 public:
  PolicyService(Batcher* batcher, const LimitsConfig& limits = {}, Metrics* metrics = nullptr)
      : batcher_(batcher),
        metrics_(metrics),
        sessions_(size_t(limits.max_sessions), limits.session_idle_s, metrics) {}
  Metrics* metrics() const { return metrics_; }
  size_t open_sessions() const { return sessions_.size(); }
  void SetExperimentHandlers(ExperimentHandlers h) { experiments_ = std::move(h); }
  // Bearer tokens (null: every call passes) and the admin reload.
  void SetAuth(TokenAuth* auth) { auth_ = auth; }
  void SetReload(ReloadFn reload) { reload_ = std::move(reload); }

  grpc::ServerUnaryReactor* Predict(grpc::CallbackServerContext* ctx,
                                    const v1::PredictRequest* request,
                                    v1::PredictResponse* response) override;
  grpc::ServerBidiReactor<v1::PredictRequest, v1::PredictResponse>* StreamPredict(
      grpc::CallbackServerContext* ctx) override;
  grpc::ServerUnaryReactor* ListPolicies(grpc::CallbackServerContext* ctx,
                                         const v1::ListPoliciesRequest* request,
                                         v1::ListPoliciesResponse* response) override;
  grpc::ServerUnaryReactor* DescribePolicy(grpc::CallbackServerContext* ctx,
                                           const v1::DescribePolicyRequest* request,
                                           v1::PolicyDescription* response) override;
  grpc::ServerUnaryReactor* ReportOutcome(grpc::CallbackServerContext* ctx,
                                          const v1::ReportOutcomeRequest* request,
                                          v1::ReportOutcomeResponse* response) override;
  grpc::ServerUnaryReactor* GetExperiment(grpc::CallbackServerContext* ctx,
                                          const v1::GetExperimentRequest* request,
                                          v1::ExperimentReport* response) override;
  grpc::ServerUnaryReactor* Reload(grpc::CallbackServerContext* ctx,
                                   const v1::ReloadRequest* request,
                                   v1::ReloadResponse* response) override;

  // The call's bearer-token check for `scope`, and the token's robot prefix against the robot the
  // call acts for (nullopt: a call that acts for no robot).
  Status Authorize(const grpc::CallbackServerContext* ctx, Scope scope,
                   const std::optional<std::string>& robot_id) const;

 private:
  Batcher* batcher_;
  Metrics* metrics_;
  ExperimentHandlers experiments_;
  TokenAuth* auth_ = nullptr;
  ReloadFn reload_;
  SessionRegistry sessions_;
};

}  // namespace omnid
