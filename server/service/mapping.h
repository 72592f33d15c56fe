// The service's mapping between the public API (omnid.v1 protos) and the engine's own types:
// PredictRequest -> PredictInput, PredictResult -> PredictResponse, Policy -> PolicyDescription,
// and the experiment layer's reports (ReportOutcomeRequest -> OutcomeReport, OutcomeAck ->
// ReportOutcomeResponse, ExperimentSummary -> ExperimentReport).
// server/engine includes no proto header; this is the only place the two meet.
#pragma once

#include "engine/policy.h"
#include "engine/request.h"
#include "experiment/experiment_types.h"
#include "omnid/v1/policy.pb.h"

namespace omnid {

// Byte fields of the input are views into `r`, which must outlive it.
void ToObservationInput(const v1::Observation& o, ObservationInput* out);
void ToPredictInput(const v1::PredictRequest& r, PredictInput* out);
void ToPredictResponse(const PredictResult& r, v1::PredictResponse* out);
v1::PolicyDescription Describe(const Policy& p);
OutcomeReport ToOutcomeReport(const v1::ReportOutcomeRequest& r);
void ToReportOutcomeResponse(const OutcomeAck& a, v1::ReportOutcomeResponse* out);
void ToExperimentReport(const ExperimentSummary& s, v1::ExperimentReport* out);

}  // namespace omnid
