#include "engine/input_batch.h"

namespace omnid {
namespace {

// Appends row r's values of one input (all steps, or one step of a [T, ...] tensor).
template <typename T>
void AppendRow(const std::vector<T>& values, int64_t steps, int step, std::vector<T>* out) {
  if (step < 0) {
    out->insert(out->end(), values.begin(), values.end());
    return;
  }
  const size_t per = values.size() / size_t(steps);
  out->insert(out->end(), values.begin() + long(size_t(step) * per),
              values.begin() + long(size_t(step + 1) * per));
}

}  // namespace

InputBatch::InputBatch(const std::vector<InputSpec>& specs, const std::vector<BatchRow>& rows,
                       int n_steps) {
  const size_t B = rows.size();
  const bool one_step = B > 0 && rows[0].step >= 0;
  f32_.resize(specs.size());
  u8_.resize(specs.size());
  for (size_t i = 0; i < specs.size(); ++i) {
    const PreparedInput& first = (*rows[0].inputs)[i];
    omnid_tensor t{};
    t.name = specs[i].name.c_str();
    t.dtype = first.dtype;
    t.ndim = int32_t(first.shape.size() + 1);
    t.shape[0] = int64_t(B);
    for (size_t d = 0; d < first.shape.size() && d < 5; ++d) t.shape[d + 1] = first.shape[d];
    if (one_step) t.shape[1] = 1;
    const int64_t steps = first.shape.empty() ? 1 : first.shape[0];
    if (first.dtype == OMNID_DTYPE_U8) {
      u8_[i].reserve(first.u8.size() * B);
      for (const BatchRow& r : rows) AppendRow((*r.inputs)[i].u8, steps, r.step, &u8_[i]);
      t.data = u8_[i].data();
    } else {
      f32_[i].reserve(first.f32.size() * B);
      for (const BatchRow& r : rows) AppendRow((*r.inputs)[i].f32, steps, r.step, &f32_[i]);
      t.data = f32_[i].data();
    }
    tensors_.push_back(t);
  }
  for (const BatchRow& r : rows) {
    robot_ids_.push_back(r.robot_id->c_str());
    episode_ids_.push_back(r.episode_id->c_str());
  }
  batch_.batch = int64_t(B);
  batch_.n_steps = one_step ? 1 : n_steps;
  batch_.n_inputs = int32_t(tensors_.size());
  batch_.inputs = tensors_.data();
  batch_.robot_ids = robot_ids_.data();
  batch_.episode_ids = episode_ids_.data();
}

}  // namespace omnid
