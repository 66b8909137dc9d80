// Built-in flight paths: an orbit (helix) around one instance for scripted captures, and a
// collision-free lawn-mower at mid-height over the whole site for the mapping survey.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "capture/raycaster.h"
#include "capture/trajectory.h"
#include "core/camera.h"
#include "datasets/site.h"

namespace mavis {

struct OrbitOptions {
  int instance = -1;            // id in site.json
  double distance = 0.0;        // camera to surface, m; 0: the column's width fills half the horizontal FOV, in [1.5, 4] m
  double height_min = 0.0;      // m (world z); 0: 0.8 m above the instance's base
  double height_max = 0.0;      // m; 0: 0.8 m below its top (or the roof)
  double vertical_overlap = 0.5;  // share of the vertical footprint two helix turns overlap
  double speed = 0.5;           // m/s along the helix
  double min_clearance = 0.4;   // the path must keep this far from any surface, m

  void Check() const;
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(OrbitOptions, instance, distance, height_min, height_max, vertical_overlap,
                                                speed, min_clearance)

// world_from_cam along a helix around the instance, camera level and facing its vertical axis.
// Throws InputError when the instance does not exist or the orbit hits something.
Trajectory OrbitPath(const Site& site, const SiteRaycaster& raycaster, const Camera& camera, const OrbitOptions& options);

struct SurveyPathOptions {
  double height = 0.0;          // flight height (world z), m; 0: mid-height of the hall
  double leg_spacing = 4.0;     // distance between lawn-mower legs, m
  double margin = 1.0;          // keep this far from every surface, m
  double grid = 0.25;           // planning grid cell, m

  void Check() const;
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(SurveyPathOptions, height, leg_spacing, margin, grid)

// Waypoints (world) of a lawn-mower over the hall along its long axis, every leg end snapped
// to free space and consecutive ends joined by A* on a clearance grid at flight height, then
// shortened by line-of-sight shortcuts. Throws InputError when the site has no free space.
std::vector<Eigen::Vector3d> SurveyWaypoints(const Site& site, const SiteRaycaster& raycaster,
                                             const SurveyPathOptions& options);

}  // namespace mavis
