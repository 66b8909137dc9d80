// Global relocalisation (the paper's §Global Relocalisation, issue 16): the pose of a "kidnapped"
// MAV from one LiDAR scan (or a short local map of a few) against the prior map, with no initial
// guess but gravity. The IMU gives roll and pitch, so the scan is levelled first and only x, y, z
// and yaw are searched. A global correlative scan match in 2-D finds x, y and yaw: the map's
// vertical structure (walls, columns, the sides of clutter; horizontal surfaces left out) is
// rasterised once into a likelihood grid with a pyramid of max-grids, the levelled scan's points
// near the sensor's height are projected onto the plane, and a branch-and-bound over the whole
// map and every yaw (Hess et al. 2016, Cartographer's loop closure) returns the best distinct
// matches. Each of those gets its z from a 1-D search (floor and roof fit only at the right
// height) and is refined by VGICP (flight/localization/vgicp.h). The answer is accepted only if
// enough scan points lie on the map at the refined pose and no distinct hypothesis fits nearly as
// well: an alternative must leave several times more scan points off the map (a repetitive column
// grid, a symmetric hall). docs/localization.md, section Relocalisation.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/rigid3.h"
#include "flight/localization/vgicp.h"

namespace mavis {

struct RelocalizerOptions {
  // The map's structure grid (built once).
  double grid_resolution = 0.2;   // m: cell of the finest match grid; also the translation step of the search
  double grid_sigma = 0.2;        // m: a cell's likelihood is exp(-d² / 2σ²), d to the nearest structure cell
  // Map points between these heights above the map's floor are structure if their VGICP voxel is not a
  // horizontal surface (|normal z| above horizontal_normal_z: floor, a raised dock, a table top, beam soffits).
  // The floor is the lowest height with at least a tenth as many horizontal-surface points as the most
  // common one (a single-storey map).
  double structure_min_height = 0.5;  // m
  double structure_max_height = 5.0;  // m
  double horizontal_normal_z = 0.7;
  int min_structure_points = 10;  // map points a grid cell needs to count as structure
  int levels = 7;                 // max-grids of 1, 2, 4, ... 2^(levels-1) cells: the branch-and-bound's depth
  // The scan side: levelled points between these heights relative to the sensor (a MAV flying 1.5–3.5 m
  // above the floor of a hall sees walls and columns there, not the floor or the roof), at most max_range
  // away horizontally, thinned to one per grid cell.
  double scan_min_z = -1.0;       // m
  double scan_max_z = 1.5;        // m
  double max_range = 40.0;        // m; with grid_resolution it sets the yaw step (the farthest point moves one cell)
  int max_match_points = 1000;    // more projected points than this are strided down to it (the match's cost is linear in them)
  // Branch and bound: the mean likelihood of the projected scan points at a pose (0..1). Matches below
  // min_score are not kept; the best `hypotheses` distinct ones (further apart than distinct_distance
  // or distinct_deg) go on to z and VGICP.
  double min_score = 0.2;
  int hypotheses = 4;
  double distinct_distance = 1.0; // m
  double distinct_deg = 10.0;
  double z_step = 0.1;            // m: z of each hypothesis searched between the map's floor and roof
  VgicpOptions vgicp;             // the refinement; its voxel map (voxel_size) is also the fitness' and the z search's
  double scan_voxel = 0.3;        // m: the scan is thinned to one point per voxel for z, VGICP and the fitness
  double fitness_distance = 0.1;  // m: a scan point fits if it lies this close to a map voxel's plane
  double min_fitness = 0.9;       // share of scan points that fit: below it the answer is rejected
  // The best distinct alternative must fit at least min_fitness_margin less and leave at least
  // min_misfit_ratio times as many scan points off the map ((1 - its fitness) against (1 - the best's)).
  // A turned or shifted pose in a repetitive hall fits the floor, roof and most walls, so the fitnesses
  // of the right pose and a wrong one can be close: 0.997 against 0.986 inside a rectangular room whose
  // doors tell its two halves apart, 0.999 against 0.997 in a perfectly symmetric test hall (map sampling
  // noise), 0.92 against 0.91 would be two poorly fitting guesses.
  double min_fitness_margin = 0.005;
  double min_misfit_ratio = 1.5;
  // Threads: the process budget (core/parallel.h SetNumThreads). Nothing is random and the result
  // does not depend on the threads.
  void Check() const;  // throws InputError naming the field
};

struct RelocalizationResult {
  Rigid3d map_from_scan;          // the refined pose (meaningful when accepted, else the best rejected one)
  bool accepted = false;
  std::string reason;             // "accepted", or why not
  double fitness = 0.0;           // share of the thinned scan within fitness_distance of the map at the pose
  double second_fitness = 0.0;    // the best distinct alternative's (0 when there was none)
  int scan_points = 0;            // levelled scan points projected for the 2-D match (one per grid cell)
  double match_score = 0.0;       // the chosen hypothesis' 2-D score (mean likelihood, 0..1)
  double second_match_score = 0.0;  // the best distinct other hypothesis' (0 when there was none)
  int yaw_steps = 0;              // yaws searched
  std::int64_t nodes = 0;         // branch-and-bound candidates scored (roots included)
  double match_seconds = 0.0;     // wall time of the 2-D match (projection, rotations, branch and bound)
  double seconds = 0.0;           // wall time of Relocalize
};

// The prior map indexed once (the structure grid and its max-grids, the VGICP voxel map); then
// Relocalize is const and may be called from several threads.
class Relocalizer {
 public:
  // `map_points` in the world frame, z up (a levelled prior map: map.ply of `mavis survey`).
  explicit Relocalizer(const std::vector<Eigen::Vector3f>& map_points, const RelocalizerOptions& options = {});
  ~Relocalizer();
  Relocalizer(const Relocalizer&) = delete;
  Relocalizer& operator=(const Relocalizer&) = delete;

  const RelocalizerOptions& options() const;
  std::size_t num_structure_cells() const;  // grid cells that hold structure
  double floor_z() const;                   // the map's floor and roof heights (found in the constructor)
  double roof_z() const;

  // `scan_points` in the sensor frame, the sensor at its origin; a short local map of several scans
  // works the same if expressed in one of their frames. `gravity_in_scan`: the direction of gravity
  // in that frame (any length), e.g. R̂ᵀ·(0, 0, −1) from the estimator's attitude or the
  // accelerometer at rest. Throws InputError on a scan without finite points or a zero or
  // non-finite gravity; a scan that matches nothing is a rejected result, not an error.
  RelocalizationResult Relocalize(const std::vector<Eigen::Vector3f>& scan_points,
                                  const Eigen::Vector3d& gravity_in_scan) const;

 private:
  struct Index;
  std::unique_ptr<Index> index_;
};

}  // namespace mavis
