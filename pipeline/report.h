// The report stage: one HTML page over every stage of a batch (metrics, plots, renders).
#pragma once

#include <nlohmann/json.hpp>

#include "pipeline/stage.h"

namespace mavis {

// Inputs: every stage of the batch (input name = stage id). Writes index.html and copies
// the figures it shows (triage plots, splat test renders) beside it.
nlohmann::json RunReportStage(const StageContext& ctx);

}  // namespace mavis
