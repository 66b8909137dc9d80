// TUM RGB-D trajectories: one "timestamp tx ty tz qx qy qz qw" line per pose (docs/formats.md).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "core/rigid3.h"

namespace mavis {

// A pose at a time; the frame pair (world_from_cam, world_from_body) is given by the file name.
struct TimedPose {
  double timestamp = 0.0;  // seconds
  Rigid3d pose;
};

// Parses TUM text; `where` names the source in errors. Blank lines and lines starting with
// '#' are skipped. Throws InputError with "where:line" on a line without exactly 8 numbers,
// a non-finite value, a quaternion too close to zero to normalise, or a timestamp that an
// earlier line already has (poses are matched to frames by time).
std::vector<TimedPose> ParseTum(const std::string& text, const std::string& where);
std::vector<TimedPose> ReadTum(const std::filesystem::path& path);

// TUM text: shortest round-trip decimal numbers, so Parse(Format(x)) == x exactly.
std::string FormatTum(const std::vector<TimedPose>& poses);
// Writes atomically (temporary name, then rename).
void WriteTum(const std::filesystem::path& path, const std::vector<TimedPose>& poses);

}  // namespace mavis
