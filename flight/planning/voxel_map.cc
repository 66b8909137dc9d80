#include "flight/planning/voxel_map.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"

namespace mavis {
VoxelMap::VoxelMap(double resolution) : resolution_(resolution), inv_resolution_(1.0 / resolution) {
  MAVIS_CHECK_INPUT(resolution > 0, "voxel map: resolution must be positive, got {}", resolution);
  bits_ = 10;
  keys_.assign(std::size_t{1} << bits_, kNoVoxelKey);
  states_.assign(keys_.size(), 0);
}

void VoxelMap::Reserve(std::size_t voxels) {
  while ((std::size_t{1} << bits_) < 2 * voxels) Grow();
}

void VoxelMap::Clear() {
  std::fill(keys_.begin(), keys_.end(), kNoVoxelKey);
  size_ = 0;
  lo_ = Eigen::Vector3i::Constant(1);
  hi_ = Eigen::Vector3i::Zero();
  closed_ = false;
}

Eigen::AlignedBox3d VoxelMap::Extent() const {
  if (size_ == 0) return Eigen::AlignedBox3d();
  return Eigen::AlignedBox3d(lo_.cast<double>() * resolution_, (hi_ + Eigen::Vector3i::Ones()).cast<double>() * resolution_);
}

Eigen::Vector3i VoxelMap::Index(const Eigen::Vector3d& p) const {
  return Eigen::Vector3i(static_cast<int>(std::floor(p.x() * inv_resolution_)),
                         static_cast<int>(std::floor(p.y() * inv_resolution_)),
                         static_cast<int>(std::floor(p.z() * inv_resolution_)));
}

Eigen::Vector3d VoxelMap::Centre(const Eigen::Vector3i& index) const {
  return (index.cast<double>() + Eigen::Vector3d::Constant(0.5)) * resolution_;
}

void VoxelMap::Set(const Eigen::Vector3i& index, VoxelState state) {
  if (2 * (size_ + 1) > keys_.size()) Grow();
  const std::uint64_t key = VoxelKey(index);
  const std::size_t mask = keys_.size() - 1;
  for (std::size_t b = VoxelBucket(index, bits_);; b = (b + 1) & mask) {
    if (keys_[b] == key) {
      states_[b] = static_cast<std::uint8_t>(state);
      return;
    }
    if (keys_[b] == kNoVoxelKey) {
      keys_[b] = key;
      states_[b] = static_cast<std::uint8_t>(state);
      if (size_++ == 0) lo_ = hi_ = index;
      lo_ = lo_.cwiseMin(index);
      hi_ = hi_.cwiseMax(index);
      return;
    }
  }
}

void VoxelMap::Grow() {
  std::vector<std::uint64_t> old_keys = std::move(keys_);
  std::vector<std::uint8_t> old_states = std::move(states_);
  ++bits_;
  keys_.assign(std::size_t{1} << bits_, kNoVoxelKey);
  states_.assign(keys_.size(), 0);
  const std::size_t mask = keys_.size() - 1;
  for (std::size_t i = 0; i < old_keys.size(); ++i) {
    if (old_keys[i] == kNoVoxelKey) continue;
    std::size_t b = VoxelBucket(VoxelIndexOfKey(old_keys[i]), bits_);
    while (keys_[b] != kNoVoxelKey) b = (b + 1) & mask;
    keys_[b] = old_keys[i];
    states_[b] = old_states[i];
  }
}

bool VoxelMap::SegmentBlocked(const Eigen::Vector3d& a, const Eigen::Vector3d& b) const {
  const double length = (b - a).norm();
  const int steps = std::max(1, static_cast<int>(std::ceil(length / (0.5 * resolution_))));
  for (int i = 0; i <= steps; ++i)
    if (Blocked(Eigen::Vector3d(a + (b - a) * (static_cast<double>(i) / steps)))) return true;
  return false;
}

void VoxelMap::InsertOccupied(const std::vector<Eigen::Vector3d>& points) {
  Reserve(size_ + points.size() / 4);
  for (const auto& p : points) Set(Index(p), VoxelState::kOccupied);
}

void VoxelMap::Inflate(double radius) {
  std::vector<Eigen::Vector3i> occupied;
  ForEach([&](const Eigen::Vector3i& index, VoxelState state) {
    if (state == VoxelState::kOccupied) occupied.push_back(index);
  });
  InflateAround(occupied, radius);
}

void VoxelMap::AddObstacles(const std::vector<Eigen::Vector3d>& points, double radius) {
  std::vector<Eigen::Vector3i> added;
  for (const auto& p : points) {
    const Eigen::Vector3i v = Index(p);
    if (Get(v) == VoxelState::kOccupied) continue;
    Set(v, VoxelState::kOccupied);
    added.push_back(v);
  }
  InflateAround(added, radius);
}

void VoxelMap::CloseAtExtent() {
  closed_ = size_ > 0;
  bound_lo_ = lo_, bound_hi_ = hi_;
}

void VoxelMap::InflateAround(const std::vector<Eigen::Vector3i>& occupied, double radius) {
  if (radius <= 0) return;
  const int k = static_cast<int>(std::ceil(radius * inv_resolution_));
  std::vector<Eigen::Vector3i> offsets;
  for (int x = -k; x <= k; ++x)
    for (int y = -k; y <= k; ++y)
      for (int z = -k; z <= k; ++z)
        if ((x * x + y * y + z * z) * resolution_ * resolution_ <= radius * radius + 1e-12 && (x || y || z))
          offsets.emplace_back(x, y, z);
  for (const auto& o : occupied)
    for (const auto& d : offsets) {
      const Eigen::Vector3i v = o + d;
      const VoxelState s = Get(v);
      if (s == VoxelState::kUnknown || s == VoxelState::kFree) Set(v, VoxelState::kInflated);
    }
}

void VoxelMap::InsertRay(const Eigen::Vector3d& origin, const Eigen::Vector3d& end, bool hit) {
  Eigen::Vector3i v = Index(origin);
  const Eigen::Vector3i last = Index(end);
  const Eigen::Vector3d dir = end - origin;
  Eigen::Vector3i step;
  Eigen::Vector3d t_max, t_delta;
  for (int a = 0; a < 3; ++a) {
    step[a] = dir[a] > 0 ? 1 : (dir[a] < 0 ? -1 : 0);
    const double boundary = (v[a] + (step[a] > 0 ? 1 : 0)) * resolution_;
    t_max[a] = step[a] != 0 ? (boundary - origin[a]) / dir[a] : std::numeric_limits<double>::infinity();
    t_delta[a] = step[a] != 0 ? resolution_ / std::abs(dir[a]) : std::numeric_limits<double>::infinity();
  }
  const int max_steps = (last - v).cwiseAbs().sum() + 1;
  for (int i = 0; i < max_steps && v != last; ++i) {
    if (Get(v) != VoxelState::kOccupied) Set(v, VoxelState::kFree);
    int a = 0;
    if (t_max[1] < t_max[a]) a = 1;
    if (t_max[2] < t_max[a]) a = 2;
    v[a] += step[a];
    t_max[a] += t_delta[a];
  }
  if (hit) Set(last, VoxelState::kOccupied);
  else if (Get(last) != VoxelState::kOccupied) Set(last, VoxelState::kFree);
}

std::size_t VoxelMap::CountKnown(const Eigen::AlignedBox3d& box) const {
  const Eigen::Vector3i lo = Index(box.min()), hi = Index(box.max());
  std::size_t known = 0;
  for (int x = lo.x(); x <= hi.x(); ++x)
    for (int y = lo.y(); y <= hi.y(); ++y)
      for (int z = lo.z(); z <= hi.z(); ++z) known += Get(Eigen::Vector3i(x, y, z)) != VoxelState::kUnknown;
  return known;
}

std::size_t VoxelMap::CountInBox(const Eigen::AlignedBox3d& box) const {
  const Eigen::Vector3i lo = Index(box.min()), hi = Index(box.max());
  return static_cast<std::size_t>(hi.x() - lo.x() + 1) * (hi.y() - lo.y() + 1) * (hi.z() - lo.z() + 1);
}

VoxelMap BuildWorldModel(const std::vector<Eigen::Vector3d>& points, double resolution, double inflation) {
  MAVIS_CHECK_INPUT(inflation >= 0, "world model: inflation must be >= 0, got {}", inflation);
  VoxelMap map(resolution);
  map.InsertOccupied(points);
  map.Inflate(inflation);
  return map;
}

}  // namespace mavis
