// The report's figures of a flight and of a model's training, as standalone SVG documents.
#pragma once

#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

namespace mavis {

// The site seen from above: the segmented points (`segments_ply`, a segment stage's output;
// empty path: none) as a density image, every planned instance's footprint coloured by the
// coverage the flight gave it, the planned scan paths and transits (`plan`, plan.json, with
// its folder `plan_dir`) and the flown path (`flown_tum`, the body's true trajectory). `flight`
// is flight.json (its `instances` carry the coverage). Throws InputError on unreadable inputs.
std::string SiteFromAboveSvg(const std::filesystem::path& segments_ply, const nlohmann::json& plan,
                             const std::filesystem::path& plan_dir, const nlohmann::json& flight,
                             const std::filesystem::path& flown_tum);

// Tracking error (flown body position against the reference the tracker followed) and speed
// over the flight time, with each instance's scan shaded; from a fly log folder.
std::string TrackingSvg(const std::filesystem::path& log_dir, const nlohmann::json& flight);

// The training curve of a splat stage (its curve.csv): loss, training and held-out PSNR,
// Gaussians against iterations. "" when the file has no rows.
std::string TrainingCurveSvg(const std::filesystem::path& curve_csv);

}  // namespace mavis
