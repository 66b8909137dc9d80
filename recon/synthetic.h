// Synthetic ground truth for recon tests and benchmarks: cameras orbiting a textured column.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "recon/reconstruction.h"

namespace mavis {

struct SyntheticSceneOptions {
  int rings = 3;                    // camera heights
  int cameras_per_ring = 40;
  double orbit_radius = 3.0;        // metres from the column axis
  double ring_bottom = 0.6;         // height of the lowest ring, metres
  double ring_spacing = 0.8;
  double column_radius = 0.4;
  double column_height = 3.2;
  int num_points = 3000;            // on the column surface
  int num_floor_points = 1500;      // on the floor between the column and the orbit
  double max_incidence_deg = 60.0;  // a point is not seen more obliquely than this (as features)
  int texture_repeats = 1;          // copies of the column texture around it (4: the 90° symmetry of a
                                    // square column with the same face on every side, as in the sites)
  bool floor = true;                // RenderSyntheticColumn draws the textured floor
  Camera camera = Camera::OpenCV(640, 480, 480, 480, 320.5, 239.5, -0.12, 0.03, 4e-4, -3e-4);
  double pixel_noise = 0.3;         // px, per axis
  double position_noise = 0.05;     // m, RMS magnitude of the prior's error
  double rotation_noise_deg = 1.0;  // deg, RMS angle of the prior's error
  std::uint64_t seed = 1;
};

struct SyntheticScene {
  // images carry noisy priors (cam_from_world = prior) and noisy keypoints; points carry
  // the true tracks, not yet triangulated.
  Reconstruction reconstruction;
  std::vector<Rigid3d> true_cam_from_world;
  std::vector<Eigen::Vector3d> true_points;
};

// Deterministic for a given seed. A point is seen where it projects inside the image, faces
// the camera and the column does not hide it. Column points come first in `points`.
SyntheticScene MakeSyntheticScene(const SyntheticSceneOptions& options);

// Adds the prior error of the options to a true pose (seeded by `rng`).
Rigid3d PerturbPose(const Rigid3d& cam_from_world, double position_noise, double rotation_noise_deg,
                    cv::RNG& rng);

// Ray-traced grey image of the scene's column (a procedural blob texture on the cylinder and a
// textured floor), through the camera's distortion, for feature tests without the renderer.
cv::Mat RenderSyntheticColumn(const SyntheticSceneOptions& options, const Rigid3d& cam_from_world);

// The looking-at-the-column pose of camera `index` of the orbit (true pose).
Rigid3d SyntheticOrbitPose(const SyntheticSceneOptions& options, int index);

}  // namespace mavis
