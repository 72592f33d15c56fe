#include "policy_client.h"

#include <chrono>

#include "grpc/health/v1/health.grpc.pb.h"

namespace omnid::client {

PolicySession::~PolicySession() {
  Close();
}

grpc::Status PolicySession::Predict(const v1::PredictRequest& request,
                                    v1::PredictResponse* response) {
  if (closed_) return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "session is closed");
  if (!stream_->Write(request) || !stream_->Read(response)) {
    closed_ = true;
    stream_->WritesDone();
    return stream_->Finish();
  }
  return grpc::Status::OK;
}

grpc::Status PolicySession::Close() {
  if (closed_ || !stream_) return grpc::Status::OK;
  closed_ = true;
  stream_->WritesDone();
  v1::PredictResponse ignored;
  while (stream_->Read(&ignored)) {
  }
  return stream_->Finish();
}

PolicyClient::PolicyClient(const std::string& address, double timeout_s) : timeout_s_(timeout_s) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  args.SetMaxSendMessageSize(64 << 20);
  channel_ = grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
  stub_ = v1::PolicyService::NewStub(channel_);
}

void PolicyClient::SetDeadline(grpc::ClientContext* ctx, double timeout_s) const {
  const double t = timeout_s > 0 ? timeout_s : timeout_s_;
  if (t > 0)
    ctx->set_deadline(std::chrono::system_clock::now() +
                      std::chrono::microseconds(int64_t(t * 1e6)));
}

bool PolicyClient::WaitReady(double timeout_s) {
  return channel_->WaitForConnected(std::chrono::system_clock::now() +
                                    std::chrono::microseconds(int64_t(timeout_s * 1e6)));
}

grpc::Status PolicyClient::Health(std::string* status, const std::string& service) {
  auto stub = grpc::health::v1::Health::NewStub(channel_);
  grpc::ClientContext ctx;
  SetDeadline(&ctx, 0);
  grpc::health::v1::HealthCheckRequest req;
  req.set_service(service);
  grpc::health::v1::HealthCheckResponse resp;
  grpc::Status s = stub->Check(&ctx, req, &resp);
  if (s.ok()) *status = grpc::health::v1::HealthCheckResponse::ServingStatus_Name(resp.status());
  return s;
}

grpc::Status PolicyClient::ListPolicies(std::vector<std::string>* policies) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, 0);
  v1::ListPoliciesResponse resp;
  grpc::Status s = stub_->ListPolicies(&ctx, v1::ListPoliciesRequest(), &resp);
  if (s.ok()) policies->assign(resp.policies().begin(), resp.policies().end());
  return s;
}

grpc::Status PolicyClient::Describe(const std::string& policy, v1::PolicyDescription* out) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, 0);
  v1::DescribePolicyRequest req;
  req.set_policy(policy);
  return stub_->DescribePolicy(&ctx, req, out);
}

grpc::Status PolicyClient::Predict(const v1::PredictRequest& request, v1::PredictResponse* response,
                                   double timeout_s) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, timeout_s);
  return stub_->Predict(&ctx, request, response);
}

grpc::Status PolicyClient::ReportOutcome(const v1::ReportOutcomeRequest& request,
                                         v1::ReportOutcomeResponse* response) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, 0);
  return stub_->ReportOutcome(&ctx, request, response);
}

grpc::Status PolicyClient::GetExperiment(const std::string& name, v1::ExperimentReport* out) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, 0);
  v1::GetExperimentRequest req;
  req.set_name(name);
  return stub_->GetExperiment(&ctx, req, out);
}

std::unique_ptr<PolicySession> PolicyClient::OpenSession() {
  auto s = std::unique_ptr<PolicySession>(new PolicySession());
  s->stream_ = stub_->StreamPredict(&s->ctx_);
  return s;
}

}  // namespace omnid::client
