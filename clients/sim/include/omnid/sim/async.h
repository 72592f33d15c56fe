// Asynchronous execution (docs/realtime.md): the robot keeps executing the chunk it has while the
// next one is inferred, as a real robot does. A latency model says how many control steps pass
// between the observation a request carries and the first step its chunk can drive; a strategy
// says what happens at the switch from the old chunk to the new one.
#pragma once

#include <string>
#include <string_view>

namespace omnid::sim {

enum class LatencyKind {
  kStopTheWorld,  ///< physics waits for the server (every figure before wave 3)
  kFixed,         ///< D steps of 0.1 s, deterministic
  kMeasured,      ///< each request's own wall-clock latency x scale, rounded up to steps
};

struct LatencyModel {
  LatencyKind kind = LatencyKind::kStopTheWorld;
  int steps = 0;       ///< kFixed: D
  double scale = 1.0;  ///< kMeasured: latency multiplier (emulates a slower host)
  bool asynchronous() const { return kind != LatencyKind::kStopTheWorld; }
};

/// "fixed:D" (D >= 0), "measured" or "measured:SCALE" (SCALE > 0), "none" (stop the world).
bool ParseLatency(const std::string& text, LatencyModel* out, std::string* error);
std::string LatencyName(const LatencyModel& m);

enum class AsyncStrategy {
  kNaive,            ///< switch to the new chunk at its step D
  kLatestOnly,       ///< LeRobot: overlapping steps take the new chunk's action
  kAverage,          ///< LeRobot: 0.5 old + 0.5 new where they overlap
  kWeightedAverage,  ///< LeRobot: 0.3 old + 0.7 new
  kConservative,     ///< LeRobot: 0.7 old + 0.3 new
  kEnsemble,         ///< ACT's temporal ensembling over every live chunk, exp(-k i) weights
  kInpaint,          ///< server: gradient-free inpainting of the prefix
  kRtc,              ///< server: real-time chunking (guided inpainting, Black et al. 2025)
  kBid,              ///< server: bidirectional decoding (Liu et al. 2025), N candidates
};

bool ParseAsyncStrategy(std::string_view name, AsyncStrategy* out);
std::string_view AsyncStrategyName(AsyncStrategy s);
/// The server conditions the chunk on the prefix (inpaint, rtc, bid); the client only switches.
bool ServerSide(AsyncStrategy s);
/// The LeRobot aggregation's weight of the old chunk where old and new overlap (-1: not one).
double OldChunkWeight(AsyncStrategy s);

}  // namespace omnid::sim
