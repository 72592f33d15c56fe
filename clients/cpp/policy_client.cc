#include "policy_client.h"

#include <chrono>
#include <fstream>
#include <sstream>

#include "grpc/health/v1/health.grpc.pb.h"

namespace omnid::client {

PolicySession::~PolicySession() {
  Close();
}

grpc::Status PolicySession::Fail() {
  closed_ = true;
  stream_->WritesDone();
  failed_ = stream_->Finish();
  if (failed_.ok())  // the server ended the stream without an error: this call has no answer
    failed_ = grpc::Status(grpc::StatusCode::UNAVAILABLE, "the session's stream ended");
  return failed_;
}

grpc::Status PolicySession::Predict(const v1::PredictRequest& request,
                                    v1::PredictResponse* response) {
  if (!failed_.ok()) return failed_;
  if (closed_) return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "session is closed");
  if (!stream_->Write(request)) return Fail();
  for (; unanswered_ > 0; --unanswered_)
    if (!stream_->Read(response)) return Fail();
  if (!stream_->Read(response)) return Fail();
  return grpc::Status::OK;
}

void PolicySession::Observe(v1::PredictRequest request) {
  if (closed_) return;
  request.set_observe_only(true);
  if (!stream_->Write(request)) {
    Fail();
    return;
  }
  ++unanswered_;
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

namespace {

std::string ReadFile(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

}  // namespace

PolicyClient::PolicyClient(const std::string& address, double timeout_s, const ConnectionOptions& c)
    : token_(c.token), timeout_s_(timeout_s) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  args.SetMaxSendMessageSize(64 << 20);
  std::shared_ptr<grpc::ChannelCredentials> creds = grpc::InsecureChannelCredentials();
  if (c.tls()) {
    grpc::SslCredentialsOptions opt;
    if (!c.ca_file.empty()) opt.pem_root_certs = ReadFile(c.ca_file);
    if (!c.cert_file.empty()) opt.pem_cert_chain = ReadFile(c.cert_file);
    if (!c.key_file.empty()) opt.pem_private_key = ReadFile(c.key_file);
    creds = grpc::SslCredentials(opt);
    if (!c.server_name.empty()) args.SetSslTargetNameOverride(c.server_name);
  }
  channel_ = grpc::CreateCustomChannel(address, creds, args);
  stub_ = v1::PolicyService::NewStub(channel_);
}

void PolicyClient::Prepare(grpc::ClientContext* ctx, double timeout_s,
                           const std::string& robot_id) const {
  SetDeadline(ctx, timeout_s);
  if (!token_.empty()) ctx->AddMetadata("authorization", "Bearer " + token_);
  if (!robot_id.empty()) ctx->AddMetadata("x-omnid-robot-id", robot_id);
}

void PolicyClient::SetDeadline(grpc::ClientContext* ctx, double timeout_s) const {
  if (timeout_s < 0) return;  // no deadline (a session)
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
  Prepare(&ctx, 0);
  grpc::health::v1::HealthCheckRequest req;
  req.set_service(service);
  grpc::health::v1::HealthCheckResponse resp;
  grpc::Status s = stub->Check(&ctx, req, &resp);
  if (s.ok()) *status = grpc::health::v1::HealthCheckResponse::ServingStatus_Name(resp.status());
  return s;
}

grpc::Status PolicyClient::ListPolicies(std::vector<std::string>* policies) {
  grpc::ClientContext ctx;
  Prepare(&ctx, 0);
  v1::ListPoliciesResponse resp;
  grpc::Status s = stub_->ListPolicies(&ctx, v1::ListPoliciesRequest(), &resp);
  if (s.ok()) policies->assign(resp.policies().begin(), resp.policies().end());
  return s;
}

grpc::Status PolicyClient::Describe(const std::string& policy, v1::PolicyDescription* out) {
  grpc::ClientContext ctx;
  Prepare(&ctx, 0);
  v1::DescribePolicyRequest req;
  req.set_policy(policy);
  return stub_->DescribePolicy(&ctx, req, out);
}

grpc::Status PolicyClient::Predict(const v1::PredictRequest& request, v1::PredictResponse* response,
                                   double timeout_s) {
  grpc::ClientContext ctx;
  Prepare(&ctx, timeout_s, request.robot_id());
  return stub_->Predict(&ctx, request, response);
}

grpc::Status PolicyClient::ReportOutcome(const v1::ReportOutcomeRequest& request,
                                         v1::ReportOutcomeResponse* response) {
  grpc::ClientContext ctx;
  Prepare(&ctx, 0, request.robot_id());
  return stub_->ReportOutcome(&ctx, request, response);
}

grpc::Status PolicyClient::GetExperiment(const std::string& name, v1::ExperimentReport* out) {
  grpc::ClientContext ctx;
  Prepare(&ctx, 0);
  v1::GetExperimentRequest req;
  req.set_name(name);
  return stub_->GetExperiment(&ctx, req, out);
}

grpc::Status PolicyClient::Reload(uint64_t* generation) {
  grpc::ClientContext ctx;
  Prepare(&ctx, 0);
  v1::ReloadResponse resp;
  grpc::Status s = stub_->Reload(&ctx, v1::ReloadRequest(), &resp);
  *generation = resp.generation();
  return s;
}

std::unique_ptr<PolicySession> PolicyClient::OpenSession(const std::string& robot_id) {
  auto s = std::unique_ptr<PolicySession>(new PolicySession());
  Prepare(&s->ctx_, -1, robot_id);
  s->stream_ = stub_->StreamPredict(&s->ctx_);
  return s;
}

}  // namespace omnid::client
