// S3DIS (Stanford Large-Scale 3D Indoor Spaces) rooms as labelled clouds, to score the segment
// stage on real scans: Area_N/<room>/Annotations/<class>_<k>.txt, one object per file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "datasets/point_cloud.h"

namespace mavis {

// One annotation file of a room: its points are `count` consecutive points of the cloud.
struct S3disObject {
  std::string file;        // name inside Annotations/, e.g. "wall_3.txt"
  std::string class_name;  // "wall"
  int index = 0;           // 3
  std::uint8_t label = 0;  // DESIGN.md label (S3disLabel)
  std::int32_t instance = -1;
  std::size_t first = 0, count = 0;
};

struct S3disRoom {
  LabelledCloud cloud;  // labels and instances always present
  std::vector<S3disObject> objects;  // sorted by class name, then index
  std::vector<std::string> unknown_classes;  // labelled 0 (other), a warning each
};

// The DESIGN.md label of an S3DIS class: floor 1; ceiling and beam 2 (beams hang from the
// roof, which our convention counts as roof); wall 3; column 4; everything else 0, unknown
// classes included (`known` false for those).
std::uint8_t S3disLabel(std::string_view class_name, bool* known = nullptr);

// Reads `room_dir`/Annotations/*.txt. Instances follow docs/sites.md: every floor file is
// ground instance 1, every ceiling and beam file roof instance 2, the n-th column file (by
// index) 100 + n, the n-th wall file 200 + n (after the columns' ids should a room have 100
// or more), other classes -1. Throws InputError when the folder is not a room (no
// Annotations/), a file name is not <class>_<k>.txt, a line is malformed (file, line number
// and text) or the room has no points. Shows progress per file; warns once per unknown class.
S3disRoom ReadS3disRoom(const std::filesystem::path& room_dir);

// The points of one annotation file's text, appended to `points`: lines of six numbers
// "x y z r g b" (x y z finite; the colour is read and dropped), blank lines skipped.
// Throws InputError "FILE:LINE: ..." quoting the line on anything else.
void ParseS3disPoints(std::string_view text, const std::string& file, std::vector<Eigen::Vector3f>* points);

}  // namespace mavis
