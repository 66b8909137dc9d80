#include "flight/planning/astar.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"

namespace mavis {

void AStarOptions::Check() const {
  MAVIS_CHECK_INPUT(search_margin >= 0, "astar: search_margin must be >= 0, got {}", search_margin);
  MAVIS_CHECK_INPUT(max_cells > 27, "astar: max_cells must be > 27, got {}", max_cells);
  MAVIS_CHECK_INPUT(heuristic_weight >= 1, "astar: heuristic_weight must be >= 1, got {}", heuristic_weight);
}

AStar::AStar(AStarOptions options) : options_(options) { options_.Check(); }

AStarResult AStar::Search(const VoxelMap& map, const Eigen::Vector3d& start, const Eigen::Vector3d& goal) {
  AStarResult result;
  const Eigen::Vector3i s = map.Index(start), t = map.Index(goal);
  if (map.Blocked(t)) return result;
  if (s == t) {
    result.found = true;
    result.path = {start, goal};
    result.length = (goal - start).norm();
    return result;
  }
  // Dense search box around start and goal.
  int margin = static_cast<int>(std::ceil(options_.search_margin / map.resolution()));
  Eigen::Vector3i lo, dims;
  for (;; margin = margin * 3 / 4) {
    lo = s.cwiseMin(t) - Eigen::Vector3i::Constant(margin);
    dims = s.cwiseMax(t) + Eigen::Vector3i::Constant(margin) - lo + Eigen::Vector3i::Ones();
    if (static_cast<std::int64_t>(dims.x()) * dims.y() * dims.z() <= options_.max_cells || margin == 0) break;
  }
  const std::int64_t cells = static_cast<std::int64_t>(dims.x()) * dims.y() * dims.z();
  if (cells > options_.max_cells) return result;
  if (static_cast<std::int64_t>(g_.size()) < cells) {
    g_.resize(cells);
    parent_.resize(cells);
    seen_.assign(cells, 0);
    state_.resize(cells);
    generation_ = 0;
  }
  if (++generation_ == 0) {
    std::fill(seen_.begin(), seen_.end(), 0);
    generation_ = 1;
  }
  const int sx = dims.x(), sxy = dims.x() * dims.y();
  auto cell_of = [&](const Eigen::Vector3i& v) { return (v.x() - lo.x()) + (v.y() - lo.y()) * sx + (v.z() - lo.z()) * sxy; };
  auto index_of = [&](int c) -> Eigen::Vector3i { return Eigen::Vector3i(c % sx, (c / sx) % dims.y(), c / sxy) + lo; };
  const float w = static_cast<float>(options_.heuristic_weight);
  auto heuristic = [&](const Eigen::Vector3i& v) {
    Eigen::Vector3i d = (v - t).cwiseAbs();
    std::sort(d.data(), d.data() + 3);
    return static_cast<float>((std::sqrt(3.0) - std::sqrt(2.0)) * d[0] + (std::sqrt(2.0) - 1.0) * d[1] + d[2]);
  };
  auto touch = [&](int c, const Eigen::Vector3i& v) {
    if (seen_[c] != generation_) {
      seen_[c] = generation_;
      g_[c] = std::numeric_limits<float>::infinity();
      state_[c] = map.Blocked(v) ? 1 : 0;
    }
  };
  static const float kCost[4] = {0.0f, 1.0f, static_cast<float>(std::sqrt(2.0)), static_cast<float>(std::sqrt(3.0))};
  auto greater = [](const Node& a, const Node& b) { return a.f > b.f || (a.f == b.f && a.h > b.h); };
  heap_.clear();
  const int start_cell = cell_of(s), goal_cell = cell_of(t);
  touch(start_cell, s);
  g_[start_cell] = 0.0f;
  parent_[start_cell] = -1;
  const bool start_blocked = state_[start_cell] & 1;
  heap_.push_back({w * heuristic(s), heuristic(s), start_cell});
  bool found = false;
  while (!heap_.empty() && result.expansions < options_.max_expansions) {
    std::pop_heap(heap_.begin(), heap_.end(), greater);
    const Node node = heap_.back();
    heap_.pop_back();
    if (state_[node.cell] & 2) continue;
    state_[node.cell] |= 2;
    ++result.expansions;
    if (node.cell == goal_cell) {
      found = true;
      break;
    }
    const Eigen::Vector3i v = index_of(node.cell);
    // While inside the inflated zone around a blocked start, blocked voxels may be crossed
    // until the first free one is reached.
    const bool escaping = start_blocked && (state_[node.cell] & 1);
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          if (!dx && !dy && !dz) continue;
          const Eigen::Vector3i n = v + Eigen::Vector3i(dx, dy, dz);
          if ((n - lo).minCoeff() < 0 || (n - lo - dims).maxCoeff() >= 0) continue;
          const int c = node.cell + dx + dy * sx + dz * sxy;
          touch(c, n);
          if (state_[c] & 2) continue;
          if ((state_[c] & 1) && !(escaping && map.Get(n) == VoxelState::kInflated)) continue;
          const float g = g_[node.cell] + kCost[std::abs(dx) + std::abs(dy) + std::abs(dz)];
          if (g >= g_[c]) continue;
          g_[c] = g;
          parent_[c] = node.cell;
          const float h = heuristic(n);
          heap_.push_back({g + w * h, h, c});
          std::push_heap(heap_.begin(), heap_.end(), greater);
        }
  }
  if (!found) return result;
  std::vector<int> cells_back;
  for (int c = goal_cell; c != -1; c = parent_[c]) cells_back.push_back(c);
  result.path.reserve(cells_back.size());
  for (auto it = cells_back.rbegin(); it != cells_back.rend(); ++it) result.path.push_back(map.Centre(index_of(*it)));
  result.path.front() = start;
  result.path.back() = goal;
  for (std::size_t i = 1; i < result.path.size(); ++i) result.length += (result.path[i] - result.path[i - 1]).norm();
  result.found = true;
  return result;
}

std::vector<Eigen::Vector3d> ShortcutPath(const VoxelMap& map, const std::vector<Eigen::Vector3d>& path) {
  if (path.size() <= 2) return path;
  std::vector<Eigen::Vector3d> out{path.front()};
  std::size_t i = 0;
  while (i + 1 < path.size()) {
    std::size_t j = path.size() - 1;
    while (j > i + 1 && map.SegmentBlocked(path[i], path[j])) --j;
    out.push_back(path[j]);
    i = j;
  }
  return out;
}

}  // namespace mavis
