// The segment stage: ground, roof, walls and columns from a prior map (paper Sec. "Structure-aware perception").
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "datasets/site.h"
#include "flight/perception/csf.h"

namespace mavis {

struct SegmentOptions {
  CsfOptions csf;                       // ground; the roof uses the same cloth on the flipped cloud
  double voxel_size = 0.15;             // m, working resolution of normals, planes and clusters
  int normal_neighbours = 12;           // k nearest voxels for a normal
  double surface_max_angle_deg = 35.0;  // ground/roof points: normal within this of the ground normal
  double surface_band = 0.12;           // m, ground/roof points: this close to the cloth (noise, not pallets)
  double roof_band = 0.85;              // m, what hangs this far below the roof is roof (beams), unless wall/column
  double roof_max_angle_deg = 15.0;     // roof plane normal within this of minus the ground normal
  double min_room_height = 1.5;         // m, roof at least this far above the floor
  double plane_distance = 0.06;         // m, RANSAC inlier distance of a wall plane
  double normal_distance_weight = 0.1;  // PCL normal-plane model: weight of the normal angle
  double wall_normal_angle_deg = 30.0;  // wall inliers: point normal within this of the plane normal
  double wall_max_tilt_deg = 10.0;      // wall planes: normal within this of horizontal
  double wall_min_length = 1.2;         // m, shorter connected pieces are not walls
  double wall_min_height = 2.0;         // m, above clutter (pallet stacks, machines)
  double wall_gap = 0.4;                // m, gaps bridged when splitting a plane into instances
  double wall_max_thickness = 0.6;      // m, two parallel faces closer than this are one wall
  double wall_sample_radius = 1.5;      // m, RANSAC draws its 3 points within this radius
  double wall_min_fill = 0.4;           // share of a wall's rectangle it covers (frames cover less)
  double wall_occluder_distance = 5.0;  // m, pieces of one face merge across a gap hidden by a wall this close
  int ransac_iterations = 200;          // per plane (samples are local, so good ones are common)
  int ransac_sample = 12000;            // voxels a plane hypothesis is scored on
  int max_planes = 400;                 // upper bound of RANSAC rounds
  double cluster_tolerance = 0.2;       // m, Euclidean clustering distance
  int cluster_min_points = 20;          // voxels
  double column_min_height_ratio = 0.75;  // vertical extent / local floor-to-roof height
  double column_max_width = 1.6;        // m, largest horizontal cross-section side
  double column_max_tilt_deg = 10.0;    // principal axis within this of vertical
  double column_cell = 0.1;             // m, cell of the vertical-occupancy grid
  double column_slice = 0.25;           // m, height slice of the vertical-occupancy grid
  void Check() const;                   // throws InputError naming the bad field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(SegmentOptions, csf, voxel_size, normal_neighbours,
                                                surface_max_angle_deg, surface_band, roof_band,
                                                roof_max_angle_deg, min_room_height, plane_distance,
                                                normal_distance_weight, wall_normal_angle_deg,
                                                wall_max_tilt_deg, wall_min_length, wall_min_height, wall_gap,
                                                wall_max_thickness, wall_sample_radius, wall_min_fill,
                                                wall_occluder_distance, ransac_iterations,
                                                ransac_sample, max_planes, cluster_tolerance,
                                                cluster_min_points, column_min_height_ratio, column_max_width,
                                                column_max_tilt_deg, column_cell, column_slice)

// Cross-section of a column fitted on its points projected to the floor.
struct ColumnSection {
  bool round = false;
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  double width = 0.0, depth = 0.0;  // diameter twice when round; width along `yaw`
  double yaw = 0.0;                 // radians, in [0, pi/2)
  double circle_rms = 0.0, rectangle_rms = 0.0;  // m, distance of the points to each fitted outline
};
// Fits a circle (algebraic, then geometric residual) and a minimum-area rectangle and keeps
// the outline with the lower residual. Needs 3 or more points.
ColumnSection FitColumnSection(const std::vector<Eigen::Vector2d>& xy);

struct Segmentation {
  std::vector<std::uint8_t> label;     // per input point (Label)
  std::vector<std::int32_t> instance;  // per input point, -1 for none
  std::vector<SiteInstance> instances;
  std::vector<std::int64_t> instance_points;
  std::vector<Eigen::Vector3d> column_axis;  // per instance (zero unless a column)
  Eigen::Vector3d ground_normal = Eigen::Vector3d::UnitZ();
  Eigen::Vector3d roof_normal = -Eigen::Vector3d::UnitZ();
  bool ground_found = false, roof_found = false;
  std::size_t far_points = 0;  // finite points left out as far outside the map (FarFromTheMap)
  nlohmann::json timings = nlohmann::json::object();  // seconds per step
};

// Points far outside the bulk of the map: beyond the 0.1 % / 99.9 % quantiles of x, y or z by
// more than half the span between them (plus 1 m). One corrupt coordinate (a bit flip that puts
// a point 150 km away) would otherwise stretch the cloth and every grid to the far point.
std::vector<std::uint8_t> FarFromTheMap(const std::vector<Eigen::Vector3f>& points);

// Segments the points (non-finite ones and those FarFromTheMap stay label 0, instance -1).
// Instance ids are 0..n-1.
Segmentation Segment(const SegmentOptions& options, const std::vector<Eigen::Vector3f>& points);

// instances.json: {"instances": [InstanceToJson + "points" (+ "axis" for columns)], ...}.
nlohmann::json InstancesJson(const Segmentation& segmentation);

// Ground/roof per-point precision, recall, F1; columns/walls one-to-one matches at IoU >= `min_iou`
// (greedy by IoU) with instance precision, recall, F1; wall extraction ratio. Truth instances
// with fewer than `min_truth_points` points are not scored (listed as unobserved_truth_ids):
// 200 points of a 5 cm survey map are about half a square metre of surface.
nlohmann::json SegmentMetrics(const std::vector<std::uint8_t>& label, const std::vector<std::int32_t>& instance,
                              const std::vector<std::uint8_t>& true_label,
                              const std::vector<std::int32_t>& true_instance, double min_iou = 0.5,
                              std::int64_t min_truth_points = 200);

// The stage: reads `map_ply`, writes out_dir/segments.ply, instances.json and, with a labelled
// `truth_ply` (same points, same order), metrics.json. Returns the metrics (and timings).
nlohmann::json RunSegment(const SegmentOptions& options, const std::filesystem::path& map_ply,
                          const std::filesystem::path* truth_ply, const std::filesystem::path& out_dir);

}  // namespace mavis
