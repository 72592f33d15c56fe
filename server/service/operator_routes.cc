#include "service/operator_routes.h"

namespace omnid {

HttpResponse OperatorRoutes::Handle(const HttpRequest& request) const {
  HttpResponse r;
  if (request.path == "/metrics") {
    r.content_type = "text/plain; version=0.0.4; charset=utf-8";
    r.body = metrics_->Text();
    return r;
  }
  if (request.path == "/") {
    r.content_type = "text/html; charset=utf-8";
    r.body =
        "<!doctype html><html><head><title>omnid-server</title></head><body>"
        "<h1>omnid-server</h1><ul><li><a href=\"/metrics\">/metrics</a> (Prometheus)</li>"
        "</ul></body></html>\n";
    return r;
  }
  r.status = 404;
  r.body = "not found: this port serves /metrics and /\n";
  return r;
}

}  // namespace omnid
