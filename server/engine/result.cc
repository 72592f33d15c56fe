#include "engine/result.h"

namespace omnid {
namespace {

// The row whose chunk is returned: row 0, or bid's choice among the candidates.
size_t ChosenRow(const Plan& plan, const std::vector<SampleRow>& rows) {
  if (plan.real_time.method != RealTimeMethod::kBid || rows.size() < 2) return 0;
  std::vector<const float*> strong, weak;
  std::vector<size_t> index;
  for (size_t r = 0; r < rows.size(); ++r) {
    if (rows[r].weak) {
      weak.push_back(rows[r].sampler->result().data());
    } else {
      strong.push_back(rows[r].sampler->result().data());
      index.push_back(r);
    }
  }
  return index[ChooseCandidate(plan.real_time, strong, weak, plan.chunk_size())];
}

}  // namespace

void AssembleResult(const Plan& plan, const std::vector<SampleRow>& rows, PredictResult* r) {
  const Policy& p = *plan.policy;
  r->policy = p.name();
  r->robot_id = plan.robot_id;
  r->episode_id = plan.episode_id;
  r->actions = rows[ChosenRow(plan, rows)].sampler->result();
  const RealTimePlan& rt = plan.real_time;
  if (rt.method == RealTimeMethod::kInpaint)  // the steps that surely run are the prefix
    for (size_t i = 0; i < size_t(rt.delay) * size_t(rt.action_dim); ++i)
      r->actions[i] = rt.target[i];
  if (rt.active()) {
    r->real_time_method = RealTimeMethodName(rt.method);
    r->real_time_prefix_steps = rt.steps;
    r->real_time_prefix_error = float(PrefixError(rt, r->actions.data()));
  }
  p.Unnormalize(r->actions.data());
  r->horizon = p.horizon();
  r->action_dim = p.action_dim();
  r->n_action_steps = p.n_action_steps();
  r->dt = p.dt();
  for (size_t e = 0; e < p.num_experts(); ++e)
    r->applied_weights.emplace_back(p.expert(e).name(), plan.weights.weights[e]);
  r->skipped = plan.skipped;
  r->experiment = plan.weights.experiment;
  r->arm = plan.weights.arm;
  r->weight_source = plan.weights.source;
  r->seed = plan.seed;
}

}  // namespace omnid
