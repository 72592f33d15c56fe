// Warm-up: before a generation serves (at start and at every reload), each of its policies runs
// chunks on synthetic observations of the sizes its experts declare, at batch 1 and at a full
// batch (batching.max_batch, at most 8), so that the first real requests do not pay for the
// plugins' first calls (lazy allocations, thread pools, page faults). Readiness (grpc.health.v1
// "" and omnid.v1.PolicyService) is NOT_SERVING until it is done (docs/operations.md).
#pragma once

#include <memory>
#include <string>

#include "common/status.h"
#include "engine/batcher.h"
#include "engine/generation.h"

namespace omnid {

// Runs the warm-up chunks of every policy of `generation`; waits for them. A policy whose
// warm-up fails is reported in the status (the generation still serves: a real request would
// fail the same way and say why).
Status WarmUp(Batcher& batcher, std::shared_ptr<const Generation> generation, int max_batch,
              double* seconds);

}  // namespace omnid
