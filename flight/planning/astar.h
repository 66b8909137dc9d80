// A* on the inflated voxel grid: 26-neighbourhood, octile heuristic, buffers reused across
// searches so a replan allocates nothing once warm.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "flight/planning/voxel_map.h"

namespace mavis {

struct AStarOptions {
  double search_margin = 3.0;       // metres the search box extends beyond start and goal
  std::int64_t max_cells = 8000000;  // cap on the search box (the margin shrinks to fit)
  int max_expansions = 2000000;
  double heuristic_weight = 1.0;    // 1: optimal; > 1 trades optimality for speed
  void Check() const;
};

struct AStarResult {
  bool found = false;
  std::vector<Eigen::Vector3d> path;  // voxel centres from start to goal (start and goal exact)
  double length = 0.0;
  int expansions = 0;
};

class AStar {
 public:
  explicit AStar(AStarOptions options = {});
  // The start may lie in a blocked voxel (the search leaves it); a blocked goal fails.
  AStarResult Search(const VoxelMap& map, const Eigen::Vector3d& start, const Eigen::Vector3d& goal);

 private:
  struct Node {
    float f, h;
    std::int32_t cell;
  };
  AStarOptions options_;
  std::vector<float> g_;
  std::vector<std::int32_t> parent_;
  std::vector<std::uint32_t> seen_;    // == generation_: g_, parent_, blocked_ are valid
  std::vector<std::uint8_t> state_;    // bit 0 blocked, bit 1 closed
  std::vector<Node> heap_;
  std::uint32_t generation_ = 0;
};

// Drops intermediate points while the straight segment stays free (line-of-sight shortcut).
std::vector<Eigen::Vector3d> ShortcutPath(const VoxelMap& map, const std::vector<Eigen::Vector3d>& path);

}  // namespace mavis
