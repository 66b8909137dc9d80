// Training views for 3DGS from a capture log, a COLMAP folder or a nerfstudio folder.
#pragma once

#include <filesystem>
#include <string>

#include "splatting/trainer.h"

namespace mavis {

struct SplatDataOptions {
  // Capture log folder, a refine view set (views/<instance>.json), a COLMAP folder or a
  // nerfstudio folder (or its transforms.json).
  std::filesystem::path data;
  std::filesystem::path points;     // optional PLY of initial points: x y z [red green blue] [instance]
  std::filesystem::path cache_dir;  // decoded float images, reused across runs (required)
  int downscale = 1;                // train at 1/downscale of the image size
  int instance = -1;                // capture log: only frames (and points) of this instance; -1 all
  // capture log without points: at most this many initial points from its LiDAR scans (0: none,
  // e.g. to render or evaluate a trained model, which needs no initial points)
  int lidar_points = 100000;
  // View set of a simulated log: masks from the log's gt/ instance images of this site
  // instance where masks/ has none (the masked PSNR of one instance in a multi-instance flight); -1 off.
  int mask_instance = -1;
  void Check() const;               // throws InputError naming the field
};

// Views with pinhole cameras at training resolution: images are undistorted through the camera
// model, downscaled, converted to float and cached in cache_dir on first use, then read from
// there (one file per view, so memory does not grow with the number of views). Instance masks
// are read from DATA/masks/<image stem>.png when present (nonzero = inside). A view set brings
// its train/test split and points; COLMAP points3D and nerfstudio's ply_file_path serve as
// initial points unless `points` is given; a capture log without them initialises from its LiDAR
// scans (rig.json relates them to the camera poses), else from its sparse.ply.
TrainingData LoadTrainingData(const SplatDataOptions& options);

// Reads initialisation points (and colours when the PLY has red green blue).
void ReadInitPoints(const std::filesystem::path& path, int instance, TrainingData* data);

}  // namespace mavis
