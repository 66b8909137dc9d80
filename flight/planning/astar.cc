#include "flight/planning/astar.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <new>

#include "core/error.h"

namespace mavis {
namespace {

constexpr std::uint32_t kBlocked = 1, kClosed = 2, kOccupied = 4, kNoParent = 31;

// Lattice index of a point for cells of k voxels (from the voxel index, so both always agree).
Eigen::Vector3i LatticeIndex(const VoxelMap& map, const Eigen::Vector3d& p, int k) {
  const Eigen::Vector3i v = map.Index(p);
  if (k == 1) return v;
  auto floor_div = [k](int a) { return a >= 0 ? a / k : -((-a + k - 1) / k); };
  return Eigen::Vector3i(floor_div(v.x()), floor_div(v.y()), floor_div(v.z()));
}

// State bits of a lattice cell: blocked when any of its k³ voxels is, occupied when any is occupied.
std::uint32_t CellState(const VoxelMap& map, const Eigen::Vector3i& cell, int k) {
  if (k == 1) {
    const VoxelState s = map.Get(cell);
    return s == VoxelState::kOccupied ? kBlocked | kOccupied : s == VoxelState::kInflated ? kBlocked : 0;
  }
  std::uint32_t state = 0;
  const Eigen::Vector3i base = cell * k;
  for (int z = 0; z < k; ++z)
    for (int y = 0; y < k; ++y)
      for (int x = 0; x < k; ++x) {
        const VoxelState s = map.Get(Eigen::Vector3i(base + Eigen::Vector3i(x, y, z)));
        if (s == VoxelState::kOccupied) return kBlocked | kOccupied;
        if (s == VoxelState::kInflated) state = kBlocked;
      }
  return state;
}

}  // namespace

void AStarOptions::Check() const {
  MAVIS_CHECK_INPUT(search_margin >= 0, "astar: search_margin must be >= 0, got {}", search_margin);
  MAVIS_CHECK_INPUT(max_cells > 27, "astar: max_cells must be > 27, got {}", max_cells);
  MAVIS_CHECK_INPUT(heuristic_weight >= 1, "astar: heuristic_weight must be >= 1, got {}", heuristic_weight);
  MAVIS_CHECK_INPUT(coarsening >= 1 && coarsening <= 8, "astar: coarsening must be in [1, 8], got {}", coarsening);
}

AStar::AStar(AStarOptions options) : options_(options) { options_.Check(); }

AStarResult AStar::Search(const VoxelMap& map, const Eigen::Vector3d& start, const Eigen::Vector3d& goal) {
  const int k = options_.coarsening;
  const Eigen::Vector3i s = LatticeIndex(map, start, k), t = LatticeIndex(map, goal, k);
  // Dense search box around start and goal; the margin shrinks until it fits max_cells.
  int margin = static_cast<int>(std::ceil(options_.search_margin / (map.resolution() * k)));
  Eigen::Vector3i lo, dims;
  for (;; margin = margin * 3 / 4) {
    lo = s.cwiseMin(t) - Eigen::Vector3i::Constant(margin);
    dims = s.cwiseMax(t) + Eigen::Vector3i::Constant(margin) - lo + Eigen::Vector3i::Ones();
    if (static_cast<std::int64_t>(dims.x()) * dims.y() * dims.z() <= options_.max_cells || margin == 0) break;
  }
  return Run(map, start, goal, lo, dims, k);
}

AStarResult AStar::Search(const VoxelMap& map, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                          const Eigen::AlignedBox3d& box, int coarsening) {
  MAVIS_CHECK_INPUT(coarsening >= 1 && coarsening <= 8, "astar: coarsening must be in [1, 8], got {}", coarsening);
  // Cells of the voxels whose centres lie in the box, and those of start and goal.
  const Eigen::Vector3d half = Eigen::Vector3d::Constant(0.5 * map.resolution());
  const Eigen::Vector3i s = LatticeIndex(map, start, coarsening), t = LatticeIndex(map, goal, coarsening);
  const Eigen::Vector3i lo = LatticeIndex(map, box.min() + half, coarsening).cwiseMin(s).cwiseMin(t);
  const Eigen::Vector3i hi = LatticeIndex(map, box.max() - half, coarsening).cwiseMax(s).cwiseMax(t);
  return Run(map, start, goal, lo, hi - lo + Eigen::Vector3i::Ones(), coarsening);
}

AStarResult AStar::Run(const VoxelMap& map, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                       const Eigen::Vector3i& lo, const Eigen::Vector3i& dims, int k) {
  AStarResult result;
  if (map.Blocked(goal)) return result;
  const Eigen::Vector3i s = LatticeIndex(map, start, k), t = LatticeIndex(map, goal, k);
  if (s == t) {
    result.found = true;
    result.path = {start, goal};
    result.length = (goal - start).norm();
    return result;
  }
  const std::int64_t cells = static_cast<std::int64_t>(dims.x()) * dims.y() * dims.z();
  if (cells > options_.max_cells) return result;
  if (capacity_ < cells) {
    const std::int64_t capacity = std::min(options_.max_cells, std::max(cells, 2 * capacity_));
    cells_.reset(static_cast<Cell*>(std::calloc(capacity, sizeof(Cell))));
    if (!cells_) throw std::bad_alloc();
    capacity_ = capacity;
    generation_ = 0;
  }
  if (++generation_ >= (1u << 24)) {
    std::fill(cells_.get(), cells_.get() + capacity_, Cell{0, 0.0f});
    generation_ = 1;
  }
  const std::uint32_t stamp = generation_ << 8;
  const int sx = dims.x(), sy = dims.y(), sz = dims.z(), sxy = sx * sy;
  auto cell_of = [&](const Eigen::Vector3i& v) { return (v.x() - lo.x()) + (v.y() - lo.y()) * sx + (v.z() - lo.z()) * sxy; };
  auto index_of = [&](int c) -> Eigen::Vector3i { return Eigen::Vector3i(c % sx, (c / sx) % sy, c / sxy) + lo; };
  // Neighbour offsets in the box and their step lengths, computed once per search.
  struct Step {
    int dx, dy, dz, offset;
    float cost;
  };
  Step steps[26];
  {
    static const float kCost[4] = {0.0f, 1.0f, static_cast<float>(std::sqrt(2.0)), static_cast<float>(std::sqrt(3.0))};
    int n = 0;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx)
          if (dx || dy || dz) steps[n++] = {dx, dy, dz, dx + dy * sx + dz * sxy, kCost[std::abs(dx) + std::abs(dy) + std::abs(dz)]};
  }
  const float w = static_cast<float>(options_.heuristic_weight);
  const int tx = t.x() - lo.x(), ty = t.y() - lo.y(), tz = t.z() - lo.z();
  const float c3 = static_cast<float>(std::sqrt(3.0) - std::sqrt(2.0)), c2 = static_cast<float>(std::sqrt(2.0) - 1.0);
  auto heuristic = [&](int x, int y, int z) {  // box coordinates
    const int a = std::abs(x - tx), b = std::abs(y - ty), c = std::abs(z - tz);
    const int hi = std::max({a, b, c}), low = std::min({a, b, c});
    return c3 * static_cast<float>(low) + c2 * static_cast<float>(a + b + c - hi - low) + static_cast<float>(hi);
  };
  const int start_cell = cell_of(s), goal_cell = cell_of(t);
  auto touch = [&](int c, int x, int y, int z) -> Cell& {
    Cell& cell = cells_[c];
    if ((cell.stamp >> 8) != generation_) {
      cell.stamp = stamp | (kNoParent << 3) | CellState(map, Eigen::Vector3i(x + lo.x(), y + lo.y(), z + lo.z()), k);
      cell.g = std::numeric_limits<float>::infinity();
    }
    return cell;
  };
  auto greater = [](const Node& a, const Node& b) { return a.f > b.f || (a.f == b.f && a.h > b.h); };
  heap_.clear();
  // On a coarse lattice the cells holding start and goal count as free when their voxels are.
  const bool start_blocked = map.Blocked(start);
  touch(start_cell, s.x() - lo.x(), s.y() - lo.y(), s.z() - lo.z()).g = 0.0f;
  if (k > 1 && !start_blocked) cells_[start_cell].stamp &= ~(kBlocked | kOccupied);
  if (k > 1) touch(goal_cell, tx, ty, tz).stamp &= ~(kBlocked | kOccupied);
  const float h_start = heuristic(s.x() - lo.x(), s.y() - lo.y(), s.z() - lo.z());
  heap_.push_back({w * h_start, h_start, start_cell});
  bool found = false;
  while (!heap_.empty() && result.expansions < options_.max_expansions) {
    std::pop_heap(heap_.begin(), heap_.end(), greater);
    const Node node = heap_.back();
    heap_.pop_back();
    Cell& current = cells_[node.cell];
    if (current.stamp & kClosed) continue;
    current.stamp |= kClosed;
    ++result.expansions;
    if (node.cell == goal_cell) {
      found = true;
      break;
    }
    const int x = node.cell % sx, y = (node.cell / sx) % sy, z = node.cell / sxy;
    const bool inside = x > 0 && y > 0 && z > 0 && x < sx - 1 && y < sy - 1 && z < sz - 1;
    // While inside the inflated zone around a blocked start, inflated (not occupied) cells may
    // be crossed until the first free one is reached.
    const bool escaping = start_blocked && (current.stamp & kBlocked);
    const float g_current = current.g;
    for (int i = 0; i < 26; ++i) {
      const Step& step = steps[i];
      const int nx = x + step.dx, ny = y + step.dy, nz = z + step.dz;
      if (!inside && (nx < 0 || ny < 0 || nz < 0 || nx >= sx || ny >= sy || nz >= sz)) continue;
      const int c = node.cell + step.offset;
      Cell& next = touch(c, nx, ny, nz);
      if (next.stamp & kClosed) continue;
      if ((next.stamp & kBlocked) && !(escaping && !(next.stamp & kOccupied))) continue;
      const float g = g_current + step.cost;
      if (g >= next.g) continue;
      next.g = g;
      next.stamp = (next.stamp & ~(31u << 3)) | (static_cast<std::uint32_t>(i) << 3);
      const float h = heuristic(nx, ny, nz);
      heap_.push_back({g + w * h, h, c});
      std::push_heap(heap_.begin(), heap_.end(), greater);
    }
  }
  if (!found) return result;
  std::vector<int> cells_back{goal_cell};
  for (int c = goal_cell; c != start_cell;) {
    c -= steps[(cells_[c].stamp >> 3) & 31].offset;
    cells_back.push_back(c);
  }
  const double cell_size = map.resolution() * k;
  result.path.reserve(cells_back.size());
  for (auto it = cells_back.rbegin(); it != cells_back.rend(); ++it)
    result.path.push_back((index_of(*it).cast<double>() + Eigen::Vector3d::Constant(0.5)) * cell_size);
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
