// The refine stage: capture log (+ triage keep-list, + instances) → refined poses, a COLMAP
// text model, sparse points, per-instance view sets and initialisation points (docs/recon.md).
#pragma once

#include <filesystem>

#include <nlohmann/json.hpp>

#include "recon/features.h"
#include "recon/matching.h"
#include "recon/pose_refinement.h"
#include "recon/view_sets.h"

namespace mavis {

struct RefineOptions {
  FeatureOptions features;
  MatchingOptions matching;
  PoseRefinementOptions refinement;
  ViewSetOptions views;
  std::filesystem::path site;    // site folder: its mesh is the occluder for view sets (optional)
  std::filesystem::path map;     // prior map (map.ply): occluder without a site, init points (optional)
  double map_point_radius = 0.05;  // m, radius of a map point as an occluder
  // What the metre-valued options (baselines, min_depth, prior_position_sigma, margins, radii)
  // are in. "metres"; "scene": units of the estimated scene depth / 2.5 m, so the defaults
  // mean the same share of the scene at any scale; "auto": "scene" for COLMAP and nerfstudio
  // imports (their unit is whatever the reconstruction chose), "metres" for other logs.
  std::string units = "auto";
  void Check() const;  // throws InputError naming the field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(RefineOptions, features, matching, refinement, views, site, map,
                                                map_point_radius, units)

// Outputs in out_dir (written to a staging folder, renamed when complete): poses.tum
// (world_from_cam of every kept frame, refined or its prior), sparse/{cameras,images,points3D}.txt,
// points.ply, unrefined.csv (frame,reason), metrics.json and, with instances, views/<id>.json
// and points/<id>.ply. Returns metrics.json's content. keep_list: triage's keep.txt (frame ids);
// instances_json: {"instances": [...]} as written by the segment stage.
nlohmann::json RunRefine(const RefineOptions& options, const std::filesystem::path& log_dir,
                         const std::filesystem::path* keep_list, const std::filesystem::path* instances_json,
                         const std::filesystem::path& out_dir);

}  // namespace mavis
