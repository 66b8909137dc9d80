// Labelled point clouds (map.ply, segments.ply) in PLY or PCD, chosen by the file extension.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace mavis {

// Structure of arrays; `label` and `instance` are either empty (not stored) or one per point.
// Labels and instance ids follow DESIGN.md (label 0 other .. 4 column; instance -1 = none).
struct LabelledCloud {
  std::vector<Eigen::Vector3f> points;
  std::vector<std::uint8_t> label;
  std::vector<std::int32_t> instance;

  std::size_t size() const { return points.size(); }
  bool has_labels() const { return !label.empty(); }
  bool has_instances() const { return !instance.empty(); }
  // Throws InputError (prefixed with `where`) when label/instance are neither empty nor one per point.
  void Check(const std::string& where) const;
};

struct CloudWriteOptions {
  bool binary = true;  // PLY binary_little_endian / PCD "DATA binary"; false writes ascii
};

// .ply: element vertex with x y z (any numeric type), optional label and instance.
// .pcd: PCL's format v0.7, DATA ascii, binary or binary_compressed; fields x y z, optional
// label and instance (any numeric type, COUNT 1); other fields are skipped.
// Throws InputError naming the file on a malformed header or truncated data, and naming the
// file, property, point and value on a label that is not a whole number in 0..255 or an
// instance that is not a whole number in int32 range (whatever type the file stores them in).
LabelledCloud ReadCloud(const std::filesystem::path& path);
// Throws InputError unless the extension is one ReadCloud and WriteCloud know (.ply, .pcd; any
// case): for commands that check their output's name before long work.
void CheckCloudExtension(const std::filesystem::path& path);
// Atomic. PCD writes label as U4 and instance as I4 so PCL's PointXYZL reads it.
void WriteCloud(const std::filesystem::path& path, const LabelledCloud& cloud, const CloudWriteOptions& options = {});

}  // namespace mavis
