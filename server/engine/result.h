// The result of a request: the inverse of planning. The chosen row's chunk (bid: the candidate
// closest to the prefix; inpaint: its hard prefix steps set to the prefix), un-normalized to robot
// units, with the weights applied, the experts skipped and why, the experiment arm and what
// real-time chunking did.
#pragma once

#include <vector>

#include "engine/job.h"
#include "engine/request.h"

namespace omnid {

void AssembleResult(const Plan& plan, const std::vector<SampleRow>& rows, PredictResult* out);

}  // namespace omnid
