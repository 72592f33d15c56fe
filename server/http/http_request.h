// HttpRequest: the head of one HTTP/1.x request, parsed with hard limits. The parser is a pure
// function over the bytes a client sent (fuzz/fuzz_http.cc), so every malformed head becomes a
// status code, never an exception or a crash.
#pragma once

#include <map>
#include <string>
#include <string_view>

namespace omnid {

struct HttpLimits {
  size_t max_head_bytes = 16 * 1024;   // request line and headers together
  size_t max_target_bytes = 4 * 1024;  // the request target
  size_t max_headers = 64;
};

struct HttpRequest {
  std::string method;                          // "GET", "HEAD", ...
  std::string path;                            // the target without its query, percent-decoded
  std::map<std::string, std::string> query;    // decoded key -> value (the last one wins)
  std::string version;                         // "HTTP/1.1" or "HTTP/1.0"
  std::map<std::string, std::string> headers;  // lower-cased name -> value (repeats joined by ", ")
  size_t content_length = 0;

  // A header's value, or "" when absent.
  const std::string& header(const std::string& lower_name) const;
};

// Parses the head (everything before the blank line, without it). Returns 0 and fills *out, or
// the HTTP status to answer with (400 malformed, 414 target too long, 431 headers too large,
// 501 unknown transfer coding, 505 not HTTP/1.x) and *error saying why.
int ParseRequestHead(std::string_view head, const HttpLimits& limits, HttpRequest* out,
                     std::string* error);

// Percent-decoding of a path or query component ('+' is a space only in a query). False on a
// malformed escape or a decoded NUL.
bool PercentDecode(std::string_view in, bool query, std::string* out);

}  // namespace omnid
