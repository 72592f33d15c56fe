#include "engine/real_time.h"

#include <algorithm>
#include <cmath>

#include "engine/policy.h"

namespace omnid {
namespace {

Status CheckPrefix(const RealTimeInput& in, const Policy& p, int* steps) {
  const int A = p.action_dim(), H = p.horizon();
  if (in.prefix.empty())
    return InvalidArgument(
        "real_time.prefix: empty (send the actions that will run, or in a StreamPredict "
        "session the delay and steps executed after a chunk was answered)");
  if (in.prefix.size() % size_t(A) != 0)
    return InvalidArgument("real_time.prefix: expected a multiple of action_dim (" +
                           std::to_string(A) + ") values, got " + std::to_string(in.prefix.size()));
  *steps = int(in.prefix.size() / size_t(A));
  if (*steps > H)
    return InvalidArgument("real_time.prefix: " + std::to_string(*steps) +
                           " steps exceed the horizon (" + std::to_string(H) + ")");
  for (size_t i = 0; i < in.prefix.size(); ++i)
    if (!std::isfinite(in.prefix[i]))
      return InvalidArgument("real_time.prefix[" + std::to_string(i) + "]: non-finite value");
  if (int64_t(in.delay) >= H)
    return InvalidArgument("real_time.delay: " + std::to_string(in.delay) +
                           " must be below the horizon (" + std::to_string(H) + ")");
  if (int64_t(in.delay) > *steps)
    return InvalidArgument("real_time.delay: " + std::to_string(in.delay) + " exceeds the " +
                           std::to_string(*steps) + " steps of the prefix");
  if (in.mask_horizon != 0 &&
      (int64_t(in.mask_horizon) < in.delay || int(in.mask_horizon) > *steps))
    return InvalidArgument("real_time.mask_horizon: " + std::to_string(in.mask_horizon) +
                           " must lie between the delay (" + std::to_string(in.delay) +
                           ") and the prefix's steps (" + std::to_string(*steps) + ")");
  if (!std::isfinite(in.beta_max) || in.beta_max < 0)
    return InvalidArgument("real_time.beta_max: expected a non-negative number");
  return Status::Ok();
}

// The method the request asks for (or the policy's), checked against the experts that run.
Status ResolveMethod(const RealTimeInput& in, const Policy& p, const std::vector<bool>& runs,
                     RealTimeMethod* out) {
  const RealTimeConfig& c = p.config().real_time;
  const std::string name = in.method.empty() ? p.real_time_method() : in.method;
  if (!ParseRealTimeMethod(name, out) || *out == RealTimeMethod::kNone)
    return InvalidArgument("real_time.method: expected \"rtc\", \"inpaint\" or \"bid\", got \"" +
                           in.method + "\"");
  if (*out != RealTimeMethod::kRtc) return Status::Ok();
  for (size_t e = 0; e < p.num_experts(); ++e) {
    if (!runs[e] || p.expert(e).has_vjp()) continue;
    if (c.fallback == "inpaint") {
      *out = RealTimeMethod::kInpaint;
      return Status::Ok();
    }
    return InvalidArgument("real_time.method: rtc needs the vjp of every expert, and expert '" +
                           p.expert(e).name() + "' (plugin " + p.expert(e).plugin_name() +
                           ") offers none; policy '" + p.name() +
                           "' allows no fallback (real_time.fallback: inpaint would)");
  }
  return Status::Ok();
}

}  // namespace

const char* RealTimeMethodName(RealTimeMethod m) {
  switch (m) {
    case RealTimeMethod::kRtc: return "rtc";
    case RealTimeMethod::kInpaint: return "inpaint";
    case RealTimeMethod::kBid: return "bid";
    case RealTimeMethod::kNone: break;
  }
  return "";
}

bool ParseRealTimeMethod(const std::string& s, RealTimeMethod* out) {
  if (s == "rtc")
    *out = RealTimeMethod::kRtc;
  else if (s == "inpaint")
    *out = RealTimeMethod::kInpaint;
  else if (s == "bid")
    *out = RealTimeMethod::kBid;
  else
    return false;
  return true;
}

std::vector<float> SoftMask(int horizon, int delay, int end, const std::string& schedule) {
  std::vector<float> w(size_t(horizon), 0.0f);
  for (int i = 0; i < horizon; ++i) {
    if (i < delay) {
      w[size_t(i)] = 1.0f;
    } else if (i < end && schedule != "hard") {
      const double c = double(end - i) / double(end - delay + 1);
      w[size_t(i)] = float(schedule == "linear" ? c : c * std::expm1(c) / std::expm1(1.0));
    }
  }
  return w;
}

double GuidanceWeight(double t, double beta) {
  if (t <= 0 || t >= 1) return beta;
  return std::min(beta, ((1 - t) * (1 - t) + t * t) / (t * (1 - t)));
}

Status CheckRealTimeInput(const RealTimeInput& in, const SamplerRequest& sampler, const Policy& p) {
  if (sampler.candidates != 0 && !in.present)
    return InvalidArgument("sampler.candidates: only with real_time (method bid)");
  if (!in.present) return Status::Ok();
  int K = 0;
  if (Status s = CheckPrefix(in, p, &K); !s.ok()) return s;
  RealTimeMethod m;
  if (!in.method.empty() && !ParseRealTimeMethod(in.method, &m))
    return InvalidArgument("real_time.method: expected \"rtc\", \"inpaint\" or \"bid\", got \"" +
                           in.method + "\"");
  if (!in.schedule.empty() && in.schedule != "exp" && in.schedule != "linear" &&
      in.schedule != "hard")
    return InvalidArgument("real_time.schedule: expected \"exp\", \"linear\" or \"hard\", got \"" +
                           in.schedule + "\"");
  if (sampler.candidates > 64)
    return InvalidArgument("sampler.candidates: expected 1..64, got " +
                           std::to_string(sampler.candidates));
  return Status::Ok();
}

Status MakeRealTimePlan(const RealTimeInput& in, const SamplerRequest& sampler, const Policy& p,
                        const std::vector<bool>& runs, RealTimePlan* out) {
  *out = RealTimePlan();
  if (Status s = CheckRealTimeInput(in, sampler, p); !s.ok()) return s;
  if (!in.present) return Status::Ok();
  const int K = int(in.prefix.size()) / p.action_dim();
  if (Status s = ResolveMethod(in, p, runs, &out->method); !s.ok()) return s;
  const RealTimeConfig& c = p.config().real_time;
  const std::string schedule = in.schedule.empty() ? c.schedule : in.schedule;
  const int A = p.action_dim(), H = p.horizon();
  out->delay = int(in.delay);
  out->steps = K;
  out->action_dim = A;
  out->beta_max = in.beta_max > 0 ? in.beta_max : float(c.beta_max);
  const std::vector<float> mask =
      SoftMask(H, out->delay, in.mask_horizon ? int(in.mask_horizon) : K, schedule);
  out->target.assign(size_t(H * A), 0.0f);
  std::copy(in.prefix.begin(), in.prefix.end(), out->target.begin());
  p.Normalize(out->target.data(), K);
  out->weight.resize(size_t(H * A));
  for (int h = 0; h < H; ++h)
    for (int a = 0; a < A; ++a) out->weight[size_t(h * A + a)] = mask[size_t(h)];
  if (out->method == RealTimeMethod::kBid) {
    const int n = sampler.candidates ? int(sampler.candidates) : p.config().sampler.candidates;
    if (n < 1 || n > 64)
      return InvalidArgument("sampler.candidates: expected 1..64, got " + std::to_string(n));
    out->candidates = n;
    out->weak_steps = c.bid_weak_steps;
    out->weak_candidates = c.bid_weak_steps > 0 ? n : 0;
  } else if (sampler.candidates > 1) {
    return InvalidArgument("sampler.candidates: only the bid method samples candidates");
  }
  return Status::Ok();
}

double PrefixError(const RealTimePlan& plan, const float* chunk) {
  double num = 0, den = 0;
  for (size_t i = 0; i < plan.weight.size(); ++i) {
    const double d = chunk[i] - plan.target[i];
    num += plan.weight[i] * d * d;
    den += plan.weight[i];
  }
  return den > 0 ? std::sqrt(num / den) : 0.0;
}

size_t ChooseCandidate(const RealTimePlan& plan, const std::vector<const float*>& strong,
                       const std::vector<const float*>& weak, size_t n) {
  auto dist = [&](const float* a, const float* b) {  // over the steps after the hard prefix
    double s = 0;
    for (size_t i = size_t(plan.delay) * size_t(plan.action_dim); i < n; ++i)
      s += (a[i] - b[i]) * (a[i] - b[i]);
    return std::sqrt(s);
  };
  size_t best = 0;
  double best_score = 0;
  for (size_t k = 0; k < strong.size(); ++k) {
    double backward = 0;
    for (size_t i = 0; i < n; ++i) {
      const double d = strong[k][i] - plan.target[i];
      backward += plan.weight[i] * d * d;
    }
    double forward = 0;
    if (!weak.empty()) {
      double pos = 0, neg = 0;
      for (size_t j = 0; j < strong.size(); ++j)
        if (j != k) pos += dist(strong[k], strong[j]);
      for (const float* w : weak) neg += dist(strong[k], w);
      forward =
          (strong.size() > 1 ? pos / double(strong.size() - 1) : 0.0) - neg / double(weak.size());
    }
    const double score = backward + forward;
    if (k == 0 || score < best_score) {
      best = k;
      best_score = score;
    }
  }
  return best;
}

}  // namespace omnid
