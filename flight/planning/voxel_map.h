// The world model: a hashed voxel grid (paper, Sec. IV-B-1) with free / occupied / inflated
// states, built from a point cloud or updated by ray casting LiDAR frames.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/voxel.h"

namespace mavis {

// The paper's values 0 / 1 / 2; kUnknown is a voxel the map has never seen.
enum class VoxelState : std::uint8_t { kFree = 0, kOccupied = 1, kInflated = 2, kUnknown = 255 };

// Open-addressing hash table keyed by the voxel index L = floor(p / r). The bucket comes from
// the paper's hash_Index (core/voxel.h's VoxelBucket); the full index is stored (VoxelKey) so
// distinct voxels never alias.
class VoxelMap {
 public:
  explicit VoxelMap(double resolution = 0.1);

  double resolution() const { return resolution_; }
  std::size_t size() const { return size_; }
  void Reserve(std::size_t voxels);
  void Clear();

  Eigen::Vector3i Index(const Eigen::Vector3d& p) const;
  Eigen::Vector3d Centre(const Eigen::Vector3i& index) const;

  VoxelState Get(const Eigen::Vector3i& index) const {
    if (closed_ && ((index.array() < bound_lo_.array()).any() || (index.array() > bound_hi_.array()).any()))
      return VoxelState::kOccupied;
    const std::uint64_t key = VoxelKey(index);
    const std::size_t mask = keys_.size() - 1;
    for (std::size_t b = VoxelBucket(index, bits_);; b = (b + 1) & mask) {
      const std::uint64_t k = keys_[b];
      if (k == key) return static_cast<VoxelState>(states_[b]);
      if (k == kNoVoxelKey) return VoxelState::kUnknown;
    }
  }
  VoxelState Get(const Eigen::Vector3d& p) const { return Get(Index(p)); }
  void Set(const Eigen::Vector3i& index, VoxelState state);
  // Occupied or inflated: what planners must avoid. Unknown counts as free here.
  bool Blocked(const Eigen::Vector3i& index) const {
    const VoxelState s = Get(index);
    return s == VoxelState::kOccupied || s == VoxelState::kInflated;
  }
  bool Blocked(const Eigen::Vector3d& p) const { return Blocked(Index(p)); }
  // Any blocked voxel on the straight segment a→b (sampled at half the resolution).
  bool SegmentBlocked(const Eigen::Vector3d& a, const Eigen::Vector3d& b) const;

  void InsertOccupied(const std::vector<Eigen::Vector3d>& points);
  // Marks every unknown or free voxel within `radius` of an occupied one as inflated.
  void Inflate(double radius);
  // Obstacles seen after the map was built (LiDAR returns): their voxels become occupied, and those
  // that were not occupied before are inflated by `radius`.
  void AddObstacles(const std::vector<Eigen::Vector3d>& points, double radius);
  // From now on every voxel outside the current Extent() counts as occupied: the prior map closes
  // the world, so no route leaves it through a gap in the map (a hole in the floor under a pallet,
  // the far side of a wall the survey never saw).
  void CloseAtExtent();
  // Ray casting (Amanatides–Woo): voxels from `origin` to `end` become free unless occupied,
  // the end voxel becomes occupied when `hit` (a LiDAR return) and free otherwise (max range).
  void InsertRay(const Eigen::Vector3d& origin, const Eigen::Vector3d& end, bool hit = true);

  // The box (metres) holding every stored voxel; empty for an empty map.
  Eigen::AlignedBox3d Extent() const;

  // Voxels of the box in each state; the box is in metres, voxels by their centres.
  std::size_t CountKnown(const Eigen::AlignedBox3d& box) const;
  std::size_t CountInBox(const Eigen::AlignedBox3d& box) const;

  template <typename F>
  void ForEach(F&& f) const {  // f(Eigen::Vector3i index, VoxelState state)
    for (std::size_t i = 0; i < keys_.size(); ++i)
      if (keys_[i] != kNoVoxelKey) f(VoxelIndexOfKey(keys_[i]), static_cast<VoxelState>(states_[i]));
  }

 private:
  void Grow();

  double resolution_;
  double inv_resolution_;
  std::vector<std::uint64_t> keys_;
  std::vector<std::uint8_t> states_;
  std::size_t size_ = 0;
  int bits_ = 0;
  Eigen::Vector3i lo_ = Eigen::Vector3i::Constant(1), hi_ = Eigen::Vector3i::Zero();  // index bounds of the stored voxels (when size_ > 0)
  bool closed_ = false;  // CloseAtExtent: outside [bound_lo_, bound_hi_] is occupied
  Eigen::Vector3i bound_lo_ = Eigen::Vector3i::Zero(), bound_hi_ = Eigen::Vector3i::Zero();
  void InflateAround(const std::vector<Eigen::Vector3i>& occupied, double radius);
};

// World model from a prior map: occupied at the points, inflated within `inflation` metres.
VoxelMap BuildWorldModel(const std::vector<Eigen::Vector3d>& points, double resolution, double inflation);

}  // namespace mavis
