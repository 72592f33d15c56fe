#include "service/policy_service.h"

#include <atomic>
#include <deque>

namespace omnid {
namespace {

Engine::Clock::time_point SteadyDeadline(const grpc::CallbackServerContext* ctx) {
  const auto d = ctx->deadline();
  if (d == std::chrono::system_clock::time_point::max()) return Engine::Clock::time_point::max();
  const auto left = d - std::chrono::system_clock::now();
  if (left > std::chrono::hours(24 * 365)) return Engine::Clock::time_point::max();
  return Engine::Clock::now() + std::chrono::duration_cast<Engine::Clock::duration>(left);
}

void RecordArmLatency(const ExperimentHandlers& h, const v1::PredictResponse& r) {
  if (h.latency && !r.arm().empty()) h.latency(r.experiment(), r.arm(), double(r.timings().total_us()) / 1000.0);
}

// One robot's StreamPredict session: it keeps the robot's observation history, so each request
// may carry only its newest observation. One request is in flight at a time; an error ends the
// stream with that status.
class StreamSession final : public grpc::ServerBidiReactor<v1::PredictRequest, v1::PredictResponse> {
 public:
  StreamSession(grpc::CallbackServerContext* ctx, Engine* engine, const ExperimentHandlers* experiments)
      : ctx_(ctx), engine_(engine), experiments_(experiments) {
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {  // the client closed its side
      Finish(grpc::Status::OK);
      return;
    }
    if (!request_.policy().empty()) policy_name_ = request_.policy();
    std::shared_ptr<Policy> policy = engine_->FindPolicy(policy_name_);
    if (policy == nullptr) {
      Finish(ToGrpc(NotFound("policy: no policy named '" + policy_name_ + "'")));
      return;
    }
    if (request_.episode_id() != episode_id_ || policy_name_ != history_policy_) {
      history_.clear();  // a new episode starts with a fresh history
      episode_id_ = request_.episode_id();
      history_policy_ = policy_name_;
    }
    const size_t n = size_t(policy->n_obs_steps());
    for (const auto& o : request_.observations()) {
      history_.push_back(o);
      if (history_.size() > n) history_.pop_front();
    }
    if (history_.empty()) {
      Finish(ToGrpc(InvalidArgument("observations: the first request of a session needs at least one observation")));
      return;
    }
    full_ = request_;
    full_.set_policy(policy_name_);
    full_.clear_observations();
    // Until the session has n_obs_steps observations, the oldest is repeated.
    for (size_t i = history_.size(); i < n; ++i) *full_.add_observations() = history_.front();
    for (const auto& o : history_) *full_.add_observations() = o;
    response_.Clear();
    engine_->Submit(&full_, &response_, SteadyDeadline(ctx_), [this] { return cancelled_.load(); },
                    [this](const Status& s) {
                      if (!s.ok()) {
                        Finish(ToGrpc(s));
                        return;
                      }
                      RecordArmLatency(*experiments_, response_);
                      StartWrite(&response_);
                    });
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      Finish(grpc::Status(grpc::StatusCode::CANCELLED, "stream closed"));
      return;
    }
    request_.Clear();
    StartRead(&request_);
  }

  void OnCancel() override { cancelled_ = true; }
  void OnDone() override { delete this; }

 private:
  grpc::CallbackServerContext* ctx_;
  Engine* engine_;
  const ExperimentHandlers* experiments_;
  v1::PredictRequest request_, full_;
  v1::PredictResponse response_;
  std::string policy_name_, history_policy_, episode_id_;
  std::deque<v1::Observation> history_;
  std::atomic<bool> cancelled_{false};
};

}  // namespace

grpc::Status ToGrpc(const Status& s) {
  if (s.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(static_cast<int>(s.code())), s.message());
}

grpc::ServerUnaryReactor* PolicyService::Predict(grpc::CallbackServerContext* ctx,
                                                 const v1::PredictRequest* request,
                                                 v1::PredictResponse* response) {
  auto* reactor = ctx->DefaultReactor();
  engine_->Submit(request, response, SteadyDeadline(ctx), [ctx] { return ctx->IsCancelled(); },
                  [this, reactor, response](const Status& s) {
                    if (s.ok()) RecordArmLatency(experiments_, *response);
                    reactor->Finish(ToGrpc(s));
                  });
  return reactor;
}

grpc::ServerBidiReactor<v1::PredictRequest, v1::PredictResponse>* PolicyService::StreamPredict(
    grpc::CallbackServerContext* ctx) {
  return new StreamSession(ctx, engine_, &experiments_);
}

grpc::ServerUnaryReactor* PolicyService::ListPolicies(grpc::CallbackServerContext* ctx,
                                                      const v1::ListPoliciesRequest*,
                                                      v1::ListPoliciesResponse* response) {
  for (const auto& name : engine_->PolicyNames()) response->add_policies(name);
  auto* reactor = ctx->DefaultReactor();
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

grpc::ServerUnaryReactor* PolicyService::DescribePolicy(grpc::CallbackServerContext* ctx,
                                                        const v1::DescribePolicyRequest* request,
                                                        v1::PolicyDescription* response) {
  auto* reactor = ctx->DefaultReactor();
  std::shared_ptr<Policy> p = engine_->FindPolicy(request->policy());
  if (p == nullptr) {
    reactor->Finish(ToGrpc(NotFound("policy: no policy named '" + request->policy() + "'")));
  } else {
    *response = p->Describe();
    reactor->Finish(grpc::Status::OK);
  }
  return reactor;
}

grpc::ServerUnaryReactor* PolicyService::ReportOutcome(grpc::CallbackServerContext* ctx,
                                                       const v1::ReportOutcomeRequest* request,
                                                       v1::ReportOutcomeResponse* response) {
  auto* reactor = ctx->DefaultReactor();
  if (!experiments_.report) {
    reactor->Finish(grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "no experiments configured"));
  } else {
    reactor->Finish(ToGrpc(experiments_.report(*request, response)));
  }
  return reactor;
}

grpc::ServerUnaryReactor* PolicyService::GetExperiment(grpc::CallbackServerContext* ctx,
                                                       const v1::GetExperimentRequest* request,
                                                       v1::ExperimentReport* response) {
  auto* reactor = ctx->DefaultReactor();
  if (!experiments_.get) {
    reactor->Finish(grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "no experiments configured"));
  } else {
    reactor->Finish(ToGrpc(experiments_.get(*request, response)));
  }
  return reactor;
}

}  // namespace omnid
