#include "service/operator_routes.h"

#include <chrono>

#include "service/status_pages.h"

namespace omnid {
namespace {

HttpResponse Plain(int status, const std::string& text) {
  HttpResponse r;
  r.status = status;
  r.body = text + "\n";
  return r;
}

HttpResponse Html(std::string body) {
  HttpResponse r;
  r.content_type = "text/html; charset=utf-8";
  r.body = std::move(body);
  r.headers.emplace_back("Cache-Control", "no-store");
  r.headers.emplace_back("Content-Security-Policy",
                         "default-src 'none'; style-src 'unsafe-inline'");
  return r;
}

double Now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

StatusView::Policy Describe(const Policy& p) {
  StatusView::Policy out;
  out.name = p.name();
  const SamplerConfig& sc = p.config().sampler;
  out.sampler = sc.kind + " " + std::to_string(sc.steps) + " steps";
  out.composition = p.config().composition;
  for (const auto& g : p.gates()) out.gates += (out.gates.empty() ? "" : ", ") + g->name();
  out.real_time = p.real_time_method();
  for (size_t e = 0; e < p.num_experts(); ++e) {
    const Expert& ex = p.expert(e);
    std::string model = e < p.config().experts.size() ? p.config().experts[e].config_path : "";
    model = model.substr(0, model.rfind('/'));
    model = model.substr(model.rfind('/') + 1);
    out.experts.push_back(
        {ex.name(), model, ex.plugin_name(), FamilyName(ex.spec().family), ex.has_vjp()});
  }
  return out;
}

}  // namespace

bool OperatorRoutes::Admit(const HttpRequest& request, bool experiment, HttpResponse* refusal,
                           std::string* robot_prefix) const {
  if (s_.auth == nullptr) return true;
  const std::string& token = request.header("authorization");
  omnid::Status st = s_.auth->Check(token, Scope::kReport, std::nullopt);
  if (!st.ok() && !experiment && st.code() == StatusCode::kPermissionDenied)
    st = s_.auth->Check(token, Scope::kPredict, std::nullopt);
  if (st.ok()) {
    *robot_prefix = s_.auth->RobotPrefix(token);
    return true;
  }
  const bool unauthenticated = st.code() == StatusCode::kUnauthenticated;
  *refusal = Plain(unauthenticated ? 401 : 403, st.message());
  if (unauthenticated) refusal->headers.emplace_back("WWW-Authenticate", "Bearer");
  return false;
}

HttpResponse OperatorRoutes::Status(const std::string& robot_prefix) const {
  StatusView v;
  v.now = Now();
  if (auto gen = s_.batcher->generation()) {
    v.generation = gen->id;
    for (const auto& name : gen->Names())
      if (auto p = gen->Find(name)) v.policies.push_back(Describe(*p));
  }
  v.serving = s_.serving ? s_.serving() : true;
  v.inflight = s_.batcher->inflight();
  v.sessions = s_.sessions ? s_.sessions() : 0;
  for (const RobotActivity& r : s_.metrics->Robots())
    if (r.robot_id.rfind(robot_prefix, 0) == 0) v.robots.push_back(r);
  v.latencies = s_.metrics->Latencies();
  v.stages = s_.metrics->Counters("omnid_stage_seconds_total");
  v.requests = s_.metrics->Counters("omnid_requests_total");
  v.errors = s_.metrics->RecentErrors();
  if (auto reg = s_.experiments ? s_.experiments() : nullptr) v.experiments = reg->Names();
  return Html(RenderStatusPage(v));
}

HttpResponse OperatorRoutes::Experiment(const std::string& name) const {
  auto reg = s_.experiments ? s_.experiments() : nullptr;
  ExperimentView v;
  v.now = Now();
  if (reg == nullptr || !reg->History(name, &v.arms, &v.history))
    return Plain(404, "no experiment named '" + name + "'");
  if (omnid::Status st = reg->GetExperiment(name, &v.report); !st.ok())
    return Plain(500, st.message());
  return Html(RenderExperimentPage(v));
}

HttpResponse OperatorRoutes::Handle(const HttpRequest& request) const {
  if (request.path == "/metrics") {
    HttpResponse r;
    r.content_type = "text/plain; version=0.0.4; charset=utf-8";
    r.body = s_.metrics->Text();
    return r;
  }
  const bool pages = s_.pages && s_.batcher != nullptr;
  if (request.path == "/") {
    if (!pages)
      return Html("<!doctype html><title>omnid-server</title><a href=\"/metrics\">/metrics</a>\n");
    HttpResponse r = Plain(302, "see /status");
    r.headers.emplace_back("Location", "/status");
    return r;
  }
  const bool status = request.path == "/status";
  const std::string kExp = "/experiments/";
  const bool experiment = request.path.rfind(kExp, 0) == 0 && request.path.size() > kExp.size();
  if (!pages || (!status && !experiment))
    return Plain(404, pages
                          ? "not found: this port serves /metrics, /status and /experiments/<name>"
                          : "not found: this port serves /metrics");
  HttpResponse refusal;
  std::string prefix;
  if (!Admit(request, experiment, &refusal, &prefix)) return refusal;
  return status ? Status(prefix) : Experiment(request.path.substr(kExp.size()));
}

}  // namespace omnid
