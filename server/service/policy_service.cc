#include "service/policy_service.h"

#include <atomic>
#include <deque>

#include "engine/session_frames.h"
#include "service/mapping.h"
#include "service/session_registry.h"

namespace omnid {
namespace {

Clock::time_point SteadyDeadline(const grpc::CallbackServerContext* ctx) {
  const auto d = ctx->deadline();
  if (d == std::chrono::system_clock::time_point::max()) return Clock::time_point::max();
  const auto left = d - std::chrono::system_clock::now();
  if (left > std::chrono::hours(24 * 365)) return Clock::time_point::max();
  return Clock::now() + std::chrono::duration_cast<Clock::duration>(left);
}

void RecordArmLatency(const ExperimentHandlers& h, const PredictResult& r) {
  if (h.latency && !r.arm.empty()) h.latency(r.experiment, r.arm, r.timings.total_s * 1000.0);
}

// One robot's StreamPredict session: it keeps the robot's observation history, so each request
// may carry only its newest observation, and the per-frame features of experts that encode per
// frame. One request is in flight at a time; an error ends the stream with that status.
class StreamSession final
    : public grpc::ServerBidiReactor<v1::PredictRequest, v1::PredictResponse> {
 public:
  StreamSession(grpc::CallbackServerContext* ctx, Batcher* batcher, const PolicyService* service,
                const ExperimentHandlers* experiments, SessionRegistry* registry)
      : ctx_(ctx),
        batcher_(batcher),
        service_(service),
        experiments_(experiments),
        registry_(registry) {
    SessionRegistry::Handle h;
    h.end_if_idle = [this](const char* why) { return EndIfIdle(why); };
    if (!registry_->Admit(this, std::move(h))) {
      registry_ = nullptr;
      End(Status(StatusCode::kResourceExhausted,
                 "server busy: limits.max_sessions sessions, none idle"));
      return;
    }
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) return End(Status::Ok());  // the client closed its side
    {
      std::lock_guard<std::mutex> lock(state_mu_);
      if (finished_) return;  // evicted while this read was arriving
      busy_ = true;
    }
    registry_->Touch(this);
    if (Status a = service_->Authorize(ctx_, Scope::kPredict, request_.robot_id()); !a.ok())
      return End(a);
    if (!request_.policy().empty()) policy_name_ = request_.policy();
    std::shared_ptr<const Generation> gen = batcher_->generation();
    std::shared_ptr<Policy> policy = gen ? gen->Find(policy_name_) : nullptr;
    if (gen == nullptr) return End(Status(StatusCode::kUnavailable, "policies are still loading"));
    if (policy == nullptr) return End(NoSuchPolicy(policy_name_));
    if (request_.episode_id() != episode_id_ || policy_name_ != history_policy_) {
      history_.clear();  // a new episode starts with a fresh history
      frames_ = nullptr;
      last_chunk_.clear();
      episode_id_ = request_.episode_id();
      history_policy_ = policy_name_;
    }
    const size_t n = size_t(policy->n_obs_steps());
    if (frames_ == nullptr) frames_ = std::make_shared<SessionFrames>();
    request_size_ = int64_t(request_.ByteSizeLong());
    for (v1::Observation& o : *request_.mutable_observations()) {
      auto kept = std::make_shared<v1::Observation>();
      kept->Swap(&o);  // the session keeps the frame's bytes; nothing is copied
      history_.emplace_back(std::move(kept), ++next_frame_);
      if (history_.size() > n) history_.pop_front();
    }
    request_.clear_observations();
    if (history_.empty())
      return End(InvalidArgument(
          "observations: the first request of a session needs at least one observation"));
    Submit(std::move(gen), std::move(policy));
  }

  void OnWriteDone(bool ok) override {
    if (!ok) return End(Status(StatusCode::kCancelled, "stream closed"));
    {
      std::lock_guard<std::mutex> lock(state_mu_);
      busy_ = false;
    }
    request_.Clear();
    StartRead(&request_);
  }

  void OnCancel() override { cancelled_ = true; }
  void OnDone() override {
    if (registry_) registry_->Remove(this);
    delete this;
  }

 private:
  // Finishes the stream once, with `s`.
  void End(const Status& s) {
    {
      std::lock_guard<std::mutex> lock(state_mu_);
      if (finished_) return;
      finished_ = true;
    }
    Finish(ToGrpc(s));
  }

  // The registry's eviction: only a session with no request in flight ends (with its read
  // pending, which Finish completes with ok = false).
  bool EndIfIdle(const char* why) {
    {
      std::lock_guard<std::mutex> lock(state_mu_);
      if (busy_ || finished_) return false;
      finished_ = true;
    }
    registry_ = nullptr;  // the registry has let go of this session already
    Finish(ToGrpc(Status(StatusCode::kUnavailable, why)));
    return true;
  }

  // The request over the whole history, each frame mapped from the session's copy with its id
  // (the engine prepares only frames it has not seen); until the session has n observations,
  // the oldest repeats.
  void Submit(std::shared_ptr<const Generation> gen, std::shared_ptr<Policy> policy) {
    const size_t n = size_t(policy->n_obs_steps());
    PredictInput in;
    StageTimer map_timer(service_->metrics(), policy_name_, "map");
    ToPredictInput(request_, &in);
    in.policy = policy_name_;
    in.size_bytes = request_size_;
    auto add = [&in](const std::pair<std::shared_ptr<v1::Observation>, uint64_t>& h) {
      in.observations.emplace_back();
      ToObservationInput(*h.first, &in.observations.back());
      in.observations.back().frame_id = h.second;
    };
    for (size_t i = history_.size(); i < n; ++i) add(history_.front());
    for (const auto& h : history_) add(h);
    in.session = frames_;
    in.resolved = std::move(policy);
    const bool observe_only = in.observe_only;
    if (observe_only)
      in.real_time = {};  // frames only: the request that reads them says what runs before it
    else if (Status s = SessionPrefix(&in.real_time); !s.ok())
      return End(s);
    response_.Clear();
    batcher_->SubmitOn(
        std::move(gen), std::move(in), SteadyDeadline(ctx_), [this] { return cancelled_.load(); },
        [this, observe_only](const Status& s, PredictResult&& r) {
          if (!s.ok()) return Finish(ToGrpc(s));
          if (!observe_only) {  // the chunk the session form of real time continues from
            RecordArmLatency(*experiments_, r);
            last_chunk_ = r.actions;
            last_action_dim_ = r.action_dim;
          }
          StageTimer timer(service_->metrics(), r.policy, "respond");
          ToPredictResponse(r, &response_);
          StartWrite(&response_);
        });
  }

  // The session form of real-time chunking: a request that names the delay and the steps
  // executed but no prefix gets the rest of the chunk this session sent last.
  Status SessionPrefix(RealTimeInput* rt) const {
    if (!rt->present || !rt->prefix.empty() || last_chunk_.empty()) return Status::Ok();
    const uint32_t executed = request_.real_time().executed();
    const size_t steps = last_chunk_.size() / size_t(std::max(1, last_action_dim_));
    if (executed >= steps)
      return InvalidArgument("real_time.executed: " + std::to_string(executed) +
                             " steps executed, but the last chunk had " + std::to_string(steps));
    rt->prefix.assign(last_chunk_.begin() + long(size_t(executed) * size_t(last_action_dim_)),
                      last_chunk_.end());
    return Status::Ok();
  }

  grpc::CallbackServerContext* ctx_;
  Batcher* batcher_;
  const PolicyService* service_;
  const ExperimentHandlers* experiments_;
  v1::PredictRequest request_;
  int64_t request_size_ = 0;  // the wire size of the request being served
  v1::PredictResponse response_;
  std::string policy_name_, history_policy_, episode_id_;
  // The history's observations (owned here: the engine's inputs are views into them) with each
  // frame's id, and the frames as the engine prepared them.
  std::deque<std::pair<std::shared_ptr<v1::Observation>, uint64_t>> history_;
  uint64_t next_frame_ = 0;
  std::shared_ptr<SessionFrames> frames_;
  std::vector<float> last_chunk_;  // the chunk this session sent last (robot units), this episode
  int last_action_dim_ = 0;
  std::atomic<bool> cancelled_{false};
  SessionRegistry* registry_;
  std::mutex state_mu_;
  bool busy_ = false, finished_ = false;  // a request in flight; Finish called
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
  if (Status a = Authorize(ctx, Scope::kPredict, request->robot_id()); !a.ok()) {
    reactor->Finish(ToGrpc(a));
    return reactor;
  }
  if (request->observe_only()) {
    reactor->Finish(ToGrpc(InvalidArgument(
        "observe_only: only a StreamPredict session keeps observations for a later request; a "
        "unary Predict carries its whole history")));
    return reactor;
  }
  PredictInput in;
  {
    StageTimer timer(metrics_, request->policy(), "map");
    ToPredictInput(*request, &in);
  }
  batcher_->Submit(
      std::move(in), SteadyDeadline(ctx), [ctx] { return ctx->IsCancelled(); },
      [this, reactor, response](const Status& s, PredictResult&& r) {
        if (s.ok()) {
          RecordArmLatency(experiments_, r);
          StageTimer timer(metrics_, r.policy, "respond");
          ToPredictResponse(r, response);
        }
        reactor->Finish(ToGrpc(s));
      });
  return reactor;
}

grpc::ServerBidiReactor<v1::PredictRequest, v1::PredictResponse>* PolicyService::StreamPredict(
    grpc::CallbackServerContext* ctx) {
  return new StreamSession(ctx, batcher_, this, &experiments_, &sessions_);
}

namespace {

// Finishes the reactor with the authorization failure, if any; true when the call may go on.
bool Admit(const PolicyService& service, grpc::CallbackServerContext* ctx,
           grpc::ServerUnaryReactor* reactor, Scope scope,
           const std::optional<std::string>& robot_id = std::nullopt) {
  const Status a = service.Authorize(ctx, scope, robot_id);
  if (!a.ok()) reactor->Finish(ToGrpc(a));
  return a.ok();
}

}  // namespace

Status PolicyService::Authorize(const grpc::CallbackServerContext* ctx, Scope scope,
                                const std::optional<std::string>& robot_id) const {
  if (auth_ == nullptr) return Status::Ok();
  const auto& md = ctx->client_metadata();
  auto it = md.find("authorization");
  const std::string value =
      it == md.end() ? std::string() : std::string(it->second.data(), it->second.size());
  return auth_->Check(value, scope, robot_id);
}

grpc::ServerUnaryReactor* PolicyService::ListPolicies(grpc::CallbackServerContext* ctx,
                                                      const v1::ListPoliciesRequest*,
                                                      v1::ListPoliciesResponse* response) {
  auto* reactor = ctx->DefaultReactor();
  if (!Admit(*this, ctx, reactor, Scope::kPredict)) return reactor;
  if (auto gen = batcher_->generation())
    for (const auto& name : gen->Names()) response->add_policies(name);
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

grpc::ServerUnaryReactor* PolicyService::DescribePolicy(grpc::CallbackServerContext* ctx,
                                                        const v1::DescribePolicyRequest* request,
                                                        v1::PolicyDescription* response) {
  auto* reactor = ctx->DefaultReactor();
  if (!Admit(*this, ctx, reactor, Scope::kPredict)) return reactor;
  auto gen = batcher_->generation();
  std::shared_ptr<Policy> p = gen ? gen->Find(request->policy()) : nullptr;
  if (p == nullptr) {
    reactor->Finish(ToGrpc(NoSuchPolicy(request->policy())));
  } else {
    *response = Describe(*p);
    reactor->Finish(grpc::Status::OK);
  }
  return reactor;
}

grpc::ServerUnaryReactor* PolicyService::ReportOutcome(grpc::CallbackServerContext* ctx,
                                                       const v1::ReportOutcomeRequest* request,
                                                       v1::ReportOutcomeResponse* response) {
  auto* reactor = ctx->DefaultReactor();
  if (!Admit(*this, ctx, reactor, Scope::kReport, request->robot_id())) return reactor;
  if (!experiments_.report) {
    reactor->Finish(grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "no experiments configured"));
  } else {
    experiments_.report(ToOutcomeReport(*request),
                        [reactor, response](Status s, const OutcomeAck& ack) {
                          if (s.ok()) ToReportOutcomeResponse(ack, response);
                          reactor->Finish(ToGrpc(s));
                        });
  }
  return reactor;
}

grpc::ServerUnaryReactor* PolicyService::GetExperiment(grpc::CallbackServerContext* ctx,
                                                       const v1::GetExperimentRequest* request,
                                                       v1::ExperimentReport* response) {
  auto* reactor = ctx->DefaultReactor();
  if (!Admit(*this, ctx, reactor, Scope::kReport)) return reactor;
  if (!experiments_.get) {
    reactor->Finish(grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "no experiments configured"));
  } else {
    ExperimentSummary summary;
    const Status s = experiments_.get(request->name(), &summary);
    if (s.ok()) ToExperimentReport(summary, response);
    reactor->Finish(ToGrpc(s));
  }
  return reactor;
}

grpc::ServerUnaryReactor* PolicyService::Reload(grpc::CallbackServerContext* ctx,
                                                const v1::ReloadRequest*,
                                                v1::ReloadResponse* response) {
  auto* reactor = ctx->DefaultReactor();
  if (!Admit(*this, ctx, reactor, Scope::kAdmin)) return reactor;
  if (!reload_) {
    reactor->Finish(grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "reload is not configured"));
    return reactor;
  }
  reload_("the Reload RPC from " + ctx->peer(),
          [reactor, response](const Status& s, uint64_t generation) {
            response->set_generation(generation);
            reactor->Finish(ToGrpc(s));
          });
  return reactor;
}

}  // namespace omnid
