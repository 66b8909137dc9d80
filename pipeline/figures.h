// The report's figures of a flight and of a model's training, as standalone SVG documents.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "datasets/tum.h"

namespace mavis {

// The site seen from above: the segmented points (`segments_ply`, a segment stage's output;
// empty path: none) as a density image, every planned instance's footprint coloured by the
// coverage the flight gave it, the planned scan paths and transits (`plan`, plan.json, with
// its folder `plan_dir`) and the flown path (`flown`, the body's true trajectory, body_gt.tum).
// `flight` is flight.json (its `instances` carry the coverage). Throws InputError on unreadable
// inputs.
std::string SiteFromAboveSvg(const std::filesystem::path& segments_ply, const nlohmann::json& plan,
                             const std::filesystem::path& plan_dir, const nlohmann::json& flight,
                             const std::vector<TimedPose>& flown);

// Tracking error (the flown body position against the `reference` the tracker followed, both in
// time order: a fly log's body_gt.tum and reference_body.tum) and speed over the flight time,
// with each instance's scan shaded. Throws InputError when either has fewer than two poses.
std::string TrackingSvg(const std::vector<TimedPose>& flown, const std::vector<TimedPose>& reference,
                        const nlohmann::json& flight);

// The training curve of a splat stage (its curve.csv): loss, training and held-out PSNR,
// Gaussians against iterations. "" when the file has no rows.
std::string TrainingCurveSvg(const std::filesystem::path& curve_csv);

}  // namespace mavis
