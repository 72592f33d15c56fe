// Real-time chunking (docs/realtime.md): a request may carry the actions that will execute before
// its chunk takes over (the prefix, aligned to the chunk's first steps), so that the chunk agrees
// with them at the switch. Three methods, for every family and composition:
//
//   rtc      guided inpainting (Black, Galliker, Levine 2025): at every evaluation the composed
//            denoised estimate x0 is pulled towards the prefix by pseudo-inverse guidance,
//            x0 += t w J^T (W (Y - x0)), J the Jacobian of x0 in the flow parametrization (from the
//            experts' vjp, weighted as composed), t the flow time, w = min(beta, ((1-t)^2 + t^2) /
//            (t (1 - t))) and W RTC's soft mask;
//   inpaint  gradient-free (RePaint-style): the prefix, noised to the current level, replaces the
//            masked part of every evaluation's input; the D hard steps of the result are the
//            prefix;
//   bid      bidirectional decoding (Liu et al. 2025): N candidates sampled as N rows of the batch,
//            the one closest to the prefix under W returned (optionally contrasted against
//            candidates of a weaker sampler of the same policy).
//
// The mask over the chunk's steps: 1 for i < D, then RTC's soft decay to 0 at the mask horizon E
// (exp: c (e^c - 1) / (e - 1), linear: c, c = (E - i) / (E - D + 1); hard: 0), 0 from E on.
#pragma once

#include <string>
#include <vector>

#include "common/status.h"
#include "engine/request.h"

namespace omnid {

class Policy;

enum class RealTimeMethod { kNone, kRtc, kInpaint, kBid };
const char* RealTimeMethodName(RealTimeMethod m);
bool ParseRealTimeMethod(const std::string& s, RealTimeMethod* out);

struct RealTimePlan {
  RealTimeMethod method = RealTimeMethod::kNone;
  int delay = 0, steps = 0;  // D and K (prefix steps)
  int action_dim = 0;
  std::vector<float> target;  // horizon x action_dim, normalized; 0 from step K on
  std::vector<float> weight;  // horizon x action_dim: the mask of each element's step
  float beta_max = 5.0f;
  int candidates = 1, weak_candidates = 0, weak_steps = 0;  // bid
  bool active() const { return method != RealTimeMethod::kNone; }
};

// The mask over `horizon` steps (see above); end = the mask horizon E (D <= E <= horizon).
std::vector<float> SoftMask(int horizon, int delay, int end, const std::string& schedule);

// RTC's guidance weight at flow time t (1 = noise), capped at beta.
double GuidanceWeight(double t, double beta);

// Validates the request's real-time fields against the policy (INVALID_ARGUMENT naming the field):
// the cheap checks, before anything is decoded.
Status CheckRealTimeInput(const RealTimeInput& in, const SamplerRequest& sampler, const Policy& p);
// The same, then the method (rtc needs the vjp of every expert that runs, `runs[e]`; otherwise
// INVALID_ARGUMENT naming the expert, unless the policy falls back to inpaint) and the plan.
Status MakeRealTimePlan(const RealTimeInput& in, const SamplerRequest& sampler, const Policy& p,
                        const std::vector<bool>& runs, RealTimePlan* out);

// The weighted RMS distance of a chunk (normalized) to the plan's prefix.
double PrefixError(const RealTimePlan& plan, const float* chunk);

// BID's choice among candidate chunks: the one with the least backward loss (the weighted squared
// distance to the prefix) plus, with weak candidates, the forward contrast (mean distance to the
// other strong candidates minus mean distance to the weak ones, over the steps after the prefix).
size_t ChooseCandidate(const RealTimePlan& plan, const std::vector<const float*>& strong,
                       const std::vector<const float*>& weak, size_t n);

}  // namespace omnid
