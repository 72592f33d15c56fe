// The metrics port from bytes: the HTTP head parser (server/http) and, for every head it accepts,
// the routes the listener would answer it with. Every input ends as a status code.
#include <cstdint>
#include <string_view>

#include "http/http_request.h"
#include "metrics/metrics.h"
#include "service/operator_routes.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* bytes, size_t size) {
  static omnid::Metrics metrics;
  static omnid::OperatorRoutes routes(&metrics);
  const std::string_view head(reinterpret_cast<const char*>(bytes), size);
  omnid::HttpRequest request;
  std::string error;
  const int code = omnid::ParseRequestHead(head, omnid::HttpLimits{}, &request, &error);
  if (code != 0) {
    if (code < 400 || code > 599 || error.empty()) __builtin_trap();
    return 0;
  }
  const omnid::HttpResponse r = routes.Handle(request);
  if (r.status < 200 || r.status > 599) __builtin_trap();
  return 0;
}
