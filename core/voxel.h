// The one voxel key of the project: a voxel index L = floor(p / size) packed into 64 bits, and
// the paper's spatial hash of L (Sec. IV-B-1). Callers compute L themselves (their rounding is
// part of their behaviour); this header only packs, unpacks and hashes it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace mavis {

// 21 bits per axis, biased by 2^20: each axis must lie in [-2^20, 2^20) (±105 km at 0.1 m; a
// component outside wraps). x in the low bits, then y, then z, so sorting keys orders voxels by
// (z, y, x). Bit 63 is always set, so 0 never is a key and can mark an empty hash-table slot.
inline constexpr int kVoxelKeyBits = 21;
inline constexpr std::int64_t kVoxelKeyBias = std::int64_t{1} << (kVoxelKeyBits - 1);
inline constexpr std::uint64_t kNoVoxelKey = 0;

inline std::uint64_t VoxelKey(std::int64_t x, std::int64_t y, std::int64_t z) {
  constexpr std::uint64_t mask = (std::uint64_t{1} << kVoxelKeyBits) - 1;
  return (std::uint64_t{1} << 63) | (static_cast<std::uint64_t>(x + kVoxelKeyBias) & mask) |
         ((static_cast<std::uint64_t>(y + kVoxelKeyBias) & mask) << kVoxelKeyBits) |
         ((static_cast<std::uint64_t>(z + kVoxelKeyBias) & mask) << (2 * kVoxelKeyBits));
}
inline std::uint64_t VoxelKey(const Eigen::Vector3i& index) { return VoxelKey(index.x(), index.y(), index.z()); }

// The index a key was packed from (within the range above).
inline Eigen::Vector3i VoxelIndexOfKey(std::uint64_t key) {
  constexpr std::uint64_t mask = (std::uint64_t{1} << kVoxelKeyBits) - 1;
  const auto axis = [&](int shift) { return static_cast<int>(static_cast<std::int64_t>((key >> shift) & mask) - kVoxelKeyBias); };
  return {axis(0), axis(kVoxelKeyBits), axis(2 * kVoxelKeyBits)};
}

// The paper's hash_Index = L_x + L_y·n_x + L_z·n_x·n_y (n_x = 73856093, n_y = 83492791), in unsigned
// arithmetic (wrapping instead of overflowing). Its low bits are poor: spread it (e.g. a
// multiplicative mix, VoxelBucket) before taking a table slot from it.
inline std::uint64_t VoxelHash(const Eigen::Vector3i& index) {
  constexpr std::uint64_t nx = 73856093ull, ny = 83492791ull;
  return static_cast<std::uint64_t>(static_cast<std::int64_t>(index.x())) +
         static_cast<std::uint64_t>(static_cast<std::int64_t>(index.y())) * nx +
         static_cast<std::uint64_t>(static_cast<std::int64_t>(index.z())) * nx * ny;
}

// Slot of `index` in an open-addressing table of 2^bits slots (1 ≤ bits ≤ 63): the top bits of
// the hash times the golden-ratio constant (Fibonacci hashing).
inline std::size_t VoxelBucket(const Eigen::Vector3i& index, int bits) {
  return static_cast<std::size_t>((VoxelHash(index) * 0x9E3779B97F4A7C15ull) >> (64 - bits));
}

// A fixed set of voxels, built once, → each one's position in the list it was built from.
// Open addressing (VoxelBucket, linear probing) at a load of at most one half.
class VoxelTable {
 public:
  VoxelTable() = default;
  // A repeated index keeps its first position.
  explicit VoxelTable(const std::vector<Eigen::Vector3i>& indices) {
    while ((std::size_t{1} << bits_) < 2 * indices.size()) ++bits_;
    keys_.assign(std::size_t{1} << bits_, kNoVoxelKey);
    ids_.assign(keys_.size(), -1);
    const std::size_t mask = keys_.size() - 1;
    for (std::size_t i = 0; i < indices.size(); ++i) {
      const std::uint64_t key = VoxelKey(indices[i]);
      std::size_t b = VoxelBucket(indices[i], bits_);
      while (keys_[b] != kNoVoxelKey && keys_[b] != key) b = (b + 1) & mask;
      if (keys_[b] == key) continue;
      keys_[b] = key;
      ids_[b] = static_cast<std::int32_t>(i);
    }
  }
  // Position of `index` in the list, or -1.
  int Find(const Eigen::Vector3i& index) const {
    if (keys_.empty()) return -1;
    const std::uint64_t key = VoxelKey(index);
    const std::size_t mask = keys_.size() - 1;
    for (std::size_t b = VoxelBucket(index, bits_);; b = (b + 1) & mask) {
      if (keys_[b] == key) return ids_[b];
      if (keys_[b] == kNoVoxelKey) return -1;
    }
  }

 private:
  int bits_ = 1;
  std::vector<std::uint64_t> keys_;
  std::vector<std::int32_t> ids_;
};

}  // namespace mavis
