// A* on the inflated voxel grid: 26-neighbourhood, octile heuristic, buffers reused across
// searches so a replan allocates nothing once warm.
#pragma once

#include <cstdint>
#include <cstdlib>
#include <memory>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "flight/planning/voxel_map.h"

namespace mavis {

struct AStarOptions {
  double search_margin = 3.0;       // metres the search box extends beyond start and goal
  std::int64_t max_cells = 8000000;  // cap on the search box (the margin shrinks to fit)
  int max_expansions = 2000000;
  double heuristic_weight = 1.0;    // 1: optimal; > 1 trades optimality for speed
  // Lattice step in voxels: k > 1 searches cells of k³ voxels, a cell blocked when any of its
  // voxels is (k³ times fewer cells; gaps narrower than k voxels may close).
  int coarsening = 1;
  void Check() const;
};

struct AStarResult {
  bool found = false;
  std::vector<Eigen::Vector3d> path;  // cell centres from start to goal (start and goal exact)
  double length = 0.0;
  int expansions = 0;
};

class AStar {
 public:
  explicit AStar(AStarOptions options = {});
  const AStarOptions& options() const { return options_; }
  // The start may lie in a blocked voxel (the search leaves it through inflated ones); a blocked
  // goal fails. The search box is start and goal plus `search_margin`.
  AStarResult Search(const VoxelMap& map, const Eigen::Vector3d& start, const Eigen::Vector3d& goal);
  // Same within `box` (metres: the voxels whose centres it holds, and those of start and goal)
  // on a lattice of `coarsening` voxels.
  AStarResult Search(const VoxelMap& map, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                     const Eigen::AlignedBox3d& box, int coarsening);

 private:
  struct Node {
    float f, h;
    std::int32_t cell;
  };
  // One 8-byte record per cell of the search box: stamp = generation << 8 | parent step << 3 |
  // state (bit 0 blocked, bit 1 closed, bit 2 occupied); other generations are untouched cells.
  struct Cell {
    std::uint32_t stamp;
    float g;
  };
  AStarResult Run(const VoxelMap& map, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                  const Eigen::Vector3i& lo, const Eigen::Vector3i& dims, int k);
  struct Free {
    void operator()(Cell* p) const { std::free(p); }
  };
  AStarOptions options_;
  // calloc'd: the zero pages of a large box cost nothing until a search touches them.
  std::unique_ptr<Cell[], Free> cells_;
  std::int64_t capacity_ = 0;
  std::vector<Node> heap_;
  std::uint32_t generation_ = 0;
};

// Drops intermediate points while the straight segment stays free (line-of-sight shortcut).
std::vector<Eigen::Vector3d> ShortcutPath(const VoxelMap& map, const std::vector<Eigen::Vector3d>& path);

}  // namespace mavis
