#include "omnid/sim/async.h"

#include <cmath>
#include <cstdlib>
#include <utility>

namespace omnid::sim {
namespace {

constexpr std::pair<AsyncStrategy, std::string_view> kStrategies[] = {
    {AsyncStrategy::kNaive, "naive"},
    {AsyncStrategy::kLatestOnly, "latest_only"},
    {AsyncStrategy::kAverage, "average"},
    {AsyncStrategy::kWeightedAverage, "weighted_average"},
    {AsyncStrategy::kConservative, "conservative"},
    {AsyncStrategy::kEnsemble, "ensemble"},
    {AsyncStrategy::kInpaint, "inpaint"},
    {AsyncStrategy::kRtc, "rtc"},
    {AsyncStrategy::kBid, "bid"}};

bool ParseNumber(const std::string& s, double* out) {
  if (s.empty()) return false;
  char* end = nullptr;
  *out = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size() && std::isfinite(*out);
}

}  // namespace

bool ParseLatency(const std::string& text, LatencyModel* out, std::string* error) {
  *out = LatencyModel();
  const size_t colon = text.find(':');
  const std::string kind = text.substr(0, colon);
  const std::string arg = colon == std::string::npos ? "" : text.substr(colon + 1);
  double v = 0;
  if (kind == "none" && arg.empty()) return true;
  if (kind == "fixed" && ParseNumber(arg, &v) && v >= 0 && v <= 1000 && v == std::floor(v)) {
    out->kind = LatencyKind::kFixed;
    out->steps = int(v);
    return true;
  }
  if (kind == "measured" && (arg.empty() || (ParseNumber(arg, &v) && v > 0 && v <= 1000))) {
    out->kind = LatencyKind::kMeasured;
    out->scale = arg.empty() ? 1.0 : v;
    return true;
  }
  *error = "--latency: expected fixed:D (control steps, D >= 0), measured[:SCALE] or none, got '" +
           text + "'";
  return false;
}

std::string LatencyName(const LatencyModel& m) {
  switch (m.kind) {
    case LatencyKind::kStopTheWorld: return "none";
    case LatencyKind::kFixed: return "fixed:" + std::to_string(m.steps);
    case LatencyKind::kMeasured: {
      std::string s = std::to_string(m.scale);
      while (s.size() > 1 && s.back() == '0') s.pop_back();
      if (!s.empty() && s.back() == '.') s.pop_back();
      return "measured:" + s;
    }
  }
  return "none";
}

bool ParseAsyncStrategy(std::string_view name, AsyncStrategy* out) {
  for (const auto& [s, n] : kStrategies)
    if (n == name) {
      *out = s;
      return true;
    }
  return false;
}

std::string_view AsyncStrategyName(AsyncStrategy s) {
  for (const auto& [k, n] : kStrategies)
    if (k == s) return n;
  return "naive";
}

bool ServerSide(AsyncStrategy s) {
  return s == AsyncStrategy::kInpaint || s == AsyncStrategy::kRtc || s == AsyncStrategy::kBid;
}

double OldChunkWeight(AsyncStrategy s) {
  switch (s) {
    case AsyncStrategy::kLatestOnly: return 0.0;
    case AsyncStrategy::kAverage: return 0.5;
    case AsyncStrategy::kWeightedAverage: return 0.3;
    case AsyncStrategy::kConservative: return 0.7;
    default: return -1.0;
  }
}

}  // namespace omnid::sim
