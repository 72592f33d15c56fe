#include "http/http_request.h"

#include <algorithm>
#include <cctype>

namespace omnid {
namespace {

bool IsTokenChar(unsigned char c) {
  if (std::isalnum(c)) return true;
  return std::string_view("!#$%&'*+-.^_`|~").find(char(c)) != std::string_view::npos;
}

bool IsToken(std::string_view s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) { return IsTokenChar(c); });
}

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

int Hex(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

int Fail(int code, const std::string& why, std::string* error) {
  *error = why;
  return code;
}

// "GET /path?q HTTP/1.1" into its three parts.
int ParseRequestLine(std::string_view line, const HttpLimits& limits, HttpRequest* out,
                     std::string* error) {
  const size_t sp1 = line.find(' ');
  const size_t sp2 = sp1 == std::string_view::npos ? sp1 : line.find(' ', sp1 + 1);
  if (sp2 == std::string_view::npos || line.find(' ', sp2 + 1) != std::string_view::npos)
    return Fail(400, "the request line is not METHOD TARGET VERSION", error);
  const std::string_view method = line.substr(0, sp1);
  const std::string_view target = line.substr(sp1 + 1, sp2 - sp1 - 1);
  const std::string_view version = line.substr(sp2 + 1);
  if (!IsToken(method)) return Fail(400, "the method is not a token", error);
  if (target.size() > limits.max_target_bytes)
    return Fail(414,
                "the request target exceeds " + std::to_string(limits.max_target_bytes) + " bytes",
                error);
  if (target.empty() || target.front() != '/')
    return Fail(400, "the request target must start with '/'", error);
  if (version != "HTTP/1.1" && version != "HTTP/1.0")
    return Fail(version.rfind("HTTP/", 0) == 0 ? 505 : 400, "expected HTTP/1.0 or HTTP/1.1", error);
  out->method = std::string(method);
  out->version = std::string(version);
  const size_t q = target.find('?');
  if (!PercentDecode(target.substr(0, q), false, &out->path))
    return Fail(400, "the path has a malformed percent-escape", error);
  if (q == std::string_view::npos) return 0;
  std::string_view rest = target.substr(q + 1);
  while (!rest.empty()) {
    const size_t amp = rest.find('&');
    const std::string_view pair = rest.substr(0, amp);
    const size_t eq = pair.find('=');
    std::string key, value;
    if (!PercentDecode(pair.substr(0, eq), true, &key) ||
        (eq != std::string_view::npos && !PercentDecode(pair.substr(eq + 1), true, &value)))
      return Fail(400, "the query has a malformed percent-escape", error);
    if (!key.empty()) out->query[key] = value;
    rest = amp == std::string_view::npos ? std::string_view() : rest.substr(amp + 1);
  }
  return 0;
}

int ParseHeader(std::string_view line, HttpRequest* out, std::string* error) {
  const size_t colon = line.find(':');
  if (colon == std::string_view::npos) return Fail(400, "a header line has no ':'", error);
  const std::string_view name = line.substr(0, colon);
  if (!IsToken(name)) return Fail(400, "a header name is not a token", error);
  const std::string_view value = Trim(line.substr(colon + 1));
  for (char c : value)
    if ((static_cast<unsigned char>(c) < 0x20 && c != '\t') || c == 0x7f)
      return Fail(400, "a header value holds a control character", error);
  std::string lower(name);
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return char(std::tolower(c)); });
  auto [it, fresh] = out->headers.emplace(lower, std::string(value));
  if (!fresh) {
    if (lower == "content-length" && it->second != value)
      return Fail(400, "conflicting Content-Length headers", error);
    if (lower != "content-length") it->second += ", " + std::string(value);
  }
  return 0;
}

int CheckBody(HttpRequest* out, std::string* error) {
  if (out->headers.count("transfer-encoding"))
    return Fail(501, "transfer codings are not accepted (send Content-Length)", error);
  const std::string& cl = out->header("content-length");
  if (cl.empty()) return 0;
  if (cl.size() > 12 ||
      !std::all_of(cl.begin(), cl.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return Fail(400, "Content-Length is not a number", error);
  out->content_length = size_t(std::stoull(cl));
  return 0;
}

}  // namespace

const std::string& HttpRequest::header(const std::string& lower_name) const {
  static const std::string kEmpty;
  auto it = headers.find(lower_name);
  return it == headers.end() ? kEmpty : it->second;
}

bool PercentDecode(std::string_view in, bool query, std::string* out) {
  out->clear();
  for (size_t i = 0; i < in.size(); ++i) {
    char c = in[i];
    if (c == '%') {
      if (i + 2 >= in.size()) return false;
      const int hi = Hex(in[i + 1]), lo = Hex(in[i + 2]);
      if (hi < 0 || lo < 0) return false;
      c = char(hi * 16 + lo);
      if (c == '\0') return false;
      i += 2;
    } else if (c == '+' && query) {
      c = ' ';
    }
    out->push_back(c);
  }
  return true;
}

int ParseRequestHead(std::string_view head, const HttpLimits& limits, HttpRequest* out,
                     std::string* error) {
  if (head.size() > limits.max_head_bytes)
    return Fail(431, "the request head exceeds " + std::to_string(limits.max_head_bytes) + " bytes",
                error);
  *out = HttpRequest();
  size_t pos = 0, lines = 0;
  while (pos <= head.size()) {
    size_t end = head.find('\n', pos);
    if (end == std::string_view::npos) end = head.size();
    std::string_view line = head.substr(pos, end - pos);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line.find('\r') != std::string_view::npos || line.find('\0') != std::string_view::npos)
      return Fail(400, "a bare CR or NUL in the request head", error);
    const int rc = lines == 0     ? ParseRequestLine(line, limits, out, error)
                   : line.empty() ? 0
                                  : ParseHeader(line, out, error);
    if (rc != 0) return rc;
    if (lines > limits.max_headers)
      return Fail(431, "more than " + std::to_string(limits.max_headers) + " headers", error);
    ++lines;
    pos = end + 1;
  }
  return CheckBody(out, error);
}

}  // namespace omnid
