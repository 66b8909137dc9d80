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
  // When the circle is blocked (an instance near a wall or clutter): first circle closer, down to
  // this share of the distance, else sweep the widest free arc back and forth (at least min_arc_deg).
  double min_distance_share = 0.7;
  double min_arc_deg = 90.0;

  void Check() const;
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(OrbitOptions, instance, distance, height_min, height_max, vertical_overlap,
                                                speed, min_clearance, min_distance_share, min_arc_deg)

// world_from_cam along a helix around the instance, camera level and facing its vertical axis, at
// constant speed. Near walls or clutter it circles closer or sweeps the free arc (with a warning).
// Throws InputError when the instance does not exist or not even min_arc_deg is free.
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
// to the free space connected to the first leg's start, consecutive ends joined by A* on a
// clearance grid at flight height, then shortened by line-of-sight shortcuts. Leg ends with no
// connected free cell at all are left out (listed in `skipped`, with a warning). Throws
// InputError when the site has no free space.
std::vector<Eigen::Vector3d> SurveyWaypoints(const Site& site, const SiteRaycaster& raycaster,
                                             const SurveyPathOptions& options,
                                             std::vector<Eigen::Vector3d>* skipped = nullptr);

}  // namespace mavis
