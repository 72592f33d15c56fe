// InputBatch: the one builder of a plugin call's omnid_observation_batch: contiguous [B, T, ...]
// tensors from rows' prepared inputs (or [B, 1, ...] tensors of one step of each row, for
// per-frame encoding), with the rows' robot and episode ids.
#pragma once

#include <string>
#include <vector>

#include "engine/observation.h"
#include "omnid_plugin.h"
#include "plugin/expert.h"

namespace omnid {

struct BatchRow {
  const std::vector<PreparedInput>* inputs = nullptr;
  const std::string* robot_id = nullptr;
  const std::string* episode_id = nullptr;
  int step = -1;  // >= 0: only this observation step (n_steps 1)
};

class InputBatch {
 public:
  InputBatch(const std::vector<InputSpec>& specs, const std::vector<BatchRow>& rows, int n_steps);
  InputBatch(const InputBatch&) = delete;
  InputBatch& operator=(const InputBatch&) = delete;
  const omnid_observation_batch& get() const { return batch_; }

 private:
  std::vector<std::vector<float>> f32_;
  std::vector<std::vector<uint8_t>> u8_;
  std::vector<omnid_tensor> tensors_;
  std::vector<const char*> robot_ids_, episode_ids_;
  omnid_observation_batch batch_{};
};

}  // namespace omnid
