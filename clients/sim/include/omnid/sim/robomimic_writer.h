// Writes demonstrations in robomimic's HDF5 layout (data/demo_<i>/{actions, obs/..., states,
// rewards, dones}, data attrs total and env_args, mask/train and mask/valid).
#pragma once

#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "omnid/sim/action_source.h"
#include "omnid/sim/observation.h"

namespace omnid::sim {

/// One recorded episode: frames[t] is what was observed when actions[t] was chosen.
struct Demonstration {
  std::vector<ObservationFrame> frames;  ///< with images
  std::vector<Action> actions;
  std::vector<std::vector<double>> states;  ///< TabletopEnv::State() per step
  std::uint64_t seed = 0;
  bool success = false;
};

/// Not thread-safe: one writer, one thread. Demos are numbered demo_0, demo_1, ... in the order
/// they are written.
class RobomimicWriter {
 public:
  /// Creates (truncates) `path`. env_args becomes data.attrs["env_args"] (JSON text);
  /// `settings` are written as data attributes one by one (numbers, strings, arrays of numbers).
  static std::unique_ptr<RobomimicWriter> Create(const std::string& path,
                                                 const nlohmann::json& env_args,
                                                 const nlohmann::json& settings,
                                                 std::string* error);
  ~RobomimicWriter();
  RobomimicWriter(const RobomimicWriter&) = delete;
  RobomimicWriter& operator=(const RobomimicWriter&) = delete;

  /// Appends data/demo_<n>. Fails on an empty demo or frames without images.
  bool Write(const Demonstration& demo, std::string* error);
  /// Writes data.attrs total, the train/valid masks (every 10th demo is valid) and closes.
  bool Close(std::string* error);
  int demos_written() const { return static_cast<int>(names_.size()); }

 private:
  RobomimicWriter() = default;
  std::int64_t file_ = -1, data_ = -1;
  std::vector<std::string> names_;
  long long total_samples_ = 0;
  bool camera_attrs_written_ = false;
};

}  // namespace omnid::sim
