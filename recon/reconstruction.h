// The sparse model the refine stage works on: one camera, posed images with keypoints, tracks.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/rigid3.h"

namespace mavis {

// One keypoint of one image: indices into Reconstruction::images and RefineImage::keypoints.
struct TrackElement {
  int image = -1;
  int keypoint = -1;
};

struct Point3D {
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
  std::array<std::uint8_t, 3> rgb{128, 128, 128};
  std::vector<TrackElement> track;    // every observation matching found
  std::vector<TrackElement> inliers;  // those triangulation kept; bundle adjustment uses these
  bool triangulated = false;
  double error = 0.0;  // mean reprojection error in pixels over `inliers`
};

struct RefineImage {
  int frame_id = 0;                  // CaptureFrame::id
  double timestamp = 0.0;
  std::string name;                  // image path relative to the log
  Rigid3d cam_from_world;            // the current estimate
  Rigid3d prior_cam_from_world;      // from poses.tum; the weak prior of bundle adjustment
  std::vector<Eigen::Vector2d> keypoints;  // pixels, distorted (as observed)
  std::vector<Eigen::Vector2d> rays;       // keypoints undistorted: normalised (x/z, y/z)
  bool excluded = false;             // kept out of triangulation and adjustment
  bool refined = false;              // false: left at its prior (see `unrefined_reason`)
  std::string unrefined_reason;
};

struct Reconstruction {
  Camera camera;
  std::vector<RefineImage> images;
  std::vector<Point3D> points;

  // Centre of image i in the world frame.
  Eigen::Vector3d Centre(int i) const { return images[i].cam_from_world.Inverse().translation; }
};

// Fills every image's `rays` from its keypoints through `camera` (again after intrinsics change).
void UndistortKeypoints(Reconstruction& reconstruction);

// Pixel reprojection error of a world point in image `i` (infinity behind the camera).
double ReprojectionError(const Reconstruction& reconstruction, int image, int keypoint,
                         const Eigen::Vector3d& x_in_world);

}  // namespace mavis
