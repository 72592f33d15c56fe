// PolicyClient: the C++ client of omnid.v1.PolicyService and grpc.health.v1.Health.
// Thread-safe: one client may serve many threads; a PolicySession belongs to one thread.
#pragma once

#include <grpcpp/grpcpp.h>

#include <memory>
#include <string>
#include <vector>

#include "omnid/v1/policy.grpc.pb.h"

namespace omnid::client {

// One robot's StreamPredict session: send the newest observation, get the chunk.
class PolicySession {
 public:
  ~PolicySession();
  // Writes `request` and waits for its response (after the answers to the Observe calls before
  // it). A failed call ends the session; the status then carries the server's code and message.
  grpc::Status Predict(const v1::PredictRequest& request, v1::PredictResponse* response);
  // Writes `request` as observe_only (frames ahead of the next Predict) without waiting: the
  // server prepares and encodes them meanwhile; the next Predict reads the answer. A failure
  // shows in that Predict's status.
  void Observe(v1::PredictRequest request);
  grpc::Status Close();

 private:
  friend class PolicyClient;
  PolicySession() = default;
  grpc::Status Fail();
  grpc::ClientContext ctx_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::PredictRequest, v1::PredictResponse>> stream_;
  bool closed_ = false;
  int unanswered_ = 0;   // Observe calls whose answers have not been read
  grpc::Status failed_;  // how the stream ended, once it failed
};

// How to reach a server that wants TLS (ca_file: the CA to trust; cert_file + key_file: this
// client's certificate for mTLS) or a bearer token. Empty: plaintext, no token.
struct ConnectionOptions {
  std::string ca_file, cert_file, key_file, token;
  std::string server_name;  // the name the server's certificate is checked against ("" = host)
  bool tls() const { return !ca_file.empty() || !cert_file.empty(); }
};

// Every call carries `x-omnid-robot-id` (the request's robot id) so a load balancer can keep a
// robot on one replica, and `authorization: Bearer <token>` when a token is set.
class PolicyClient {
 public:
  explicit PolicyClient(const std::string& address, double timeout_s = 30.0,
                        const ConnectionOptions& connection = {});

  // "SERVING", "NOT_SERVING", ... of the whole server ("" service).
  grpc::Status Health(std::string* status, const std::string& service = "");
  grpc::Status ListPolicies(std::vector<std::string>* policies);
  grpc::Status Describe(const std::string& policy, v1::PolicyDescription* out);
  grpc::Status Predict(const v1::PredictRequest& request, v1::PredictResponse* response,
                       double timeout_s = 0);
  grpc::Status ReportOutcome(const v1::ReportOutcomeRequest& request,
                             v1::ReportOutcomeResponse* response);
  grpc::Status GetExperiment(const std::string& name, v1::ExperimentReport* out);
  grpc::Status Reload(uint64_t* generation);
  // Opens a StreamPredict session (no deadline: sessions live as long as the robot runs).
  std::unique_ptr<PolicySession> OpenSession(const std::string& robot_id = "");

  bool WaitReady(double timeout_s);

 private:
  void SetDeadline(grpc::ClientContext* ctx, double timeout_s) const;
  void Prepare(grpc::ClientContext* ctx, double timeout_s, const std::string& robot_id = "") const;
  std::string token_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::PolicyService::Stub> stub_;
  double timeout_s_;
};

}  // namespace omnid::client
