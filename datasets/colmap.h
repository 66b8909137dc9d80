// COLMAP sparse models (cameras, images, points3D) in text and binary, read and written byte-stably.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/rigid3.h"

namespace mavis {

struct ColmapCamera {
  std::uint32_t id = 1;
  Camera camera;
};

struct ColmapImage {
  std::uint32_t id = 1;
  Rigid3d cam_from_world;  // stored as read (qw qx qy qz tx ty tz), not renormalised
  std::uint32_t camera_id = 1;
  std::string name;        // path relative to the image folder
  std::vector<Eigen::Vector2d> points2d;   // pixels, COLMAP convention (centre of top-left pixel = 0.5)
  std::vector<std::int64_t> point3d_ids;   // one per 2D point, -1 when not triangulated
};

struct ColmapTrackElement {
  std::uint32_t image_id = 0;
  std::uint32_t point2d_idx = 0;
};

struct ColmapPoint3D {
  std::uint64_t id = 0;
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
  std::array<std::uint8_t, 3> rgb{};
  double error = -1.0;  // mean reprojection error in pixels, -1 when unknown
  std::vector<ColmapTrackElement> track;
};

// How the text files spell numbers and line ends, detected on read so that rewriting a
// model gives back its bytes. COLMAP >= 3.5 writes precision(17) (the default here); older
// versions wrote the stream default of 6 significant digits. Recent COLMAP leaves a
// trailing space on POINTS2D lines and after ERROR when a track is empty; older ones do not.
struct ColmapTextStyle {
  int precision = 17;
  bool points2d_trailing_space = false;
  bool empty_track_trailing_space = false;
};

// Elements keep their file order, so text and binary round trips are byte-stable.
struct ColmapModel {
  std::vector<ColmapCamera> cameras;
  std::vector<ColmapImage> images;
  std::vector<ColmapPoint3D> points;
  ColmapTextStyle text_style;

  const ColmapCamera* FindCamera(std::uint32_t id) const;
  // Throws InputError (prefixed with `where`) on duplicate ids, bad cameras, non-finite poses,
  // and references to cameras, images, 2D or 3D points that do not exist.
  void Check(const std::string& where) const;
};

enum class ColmapFormat { kText, kBinary };

// The folder holding a model under `dir`: `dir` itself, `dir/sparse/0` or `dir/sparse`, the
// first with cameras+images in text or binary. Throws InputError listing where it looked.
std::filesystem::path FindColmapModel(const std::filesystem::path& dir, ColmapFormat* format = nullptr);

// Reads the model found by FindColmapModel (text preferred when both are present).
ColmapModel ReadColmapModel(const std::filesystem::path& dir);
// Reads cameras/images/points3D .txt or .bin from exactly `dir`; a missing points3D file means
// no points. Throws InputError naming file, line (text) or byte offset (binary) and field.
ColmapModel ReadColmapText(const std::filesystem::path& dir);
ColmapModel ReadColmapBinary(const std::filesystem::path& dir);

// Writes the three files into `dir` (each atomically); text uses model.text_style.
void WriteColmapModel(const std::filesystem::path& dir, const ColmapModel& model,
                      ColmapFormat format = ColmapFormat::kText);

// The text files as strings (what WriteColmapModel writes), for tests and hashing.
std::string FormatColmapCameras(const ColmapModel& model);
std::string FormatColmapImages(const ColmapModel& model);
std::string FormatColmapPoints3D(const ColmapModel& model);

}  // namespace mavis
