#include "recon/reconstruction.h"

#include <limits>

#include "core/parallel.h"

namespace mavis {

void UndistortKeypoints(Reconstruction& rec) {
  ParallelFor(rec.images.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      RefineImage& image = rec.images[i];
      image.rays.resize(image.keypoints.size());
      for (std::size_t k = 0; k < image.keypoints.size(); ++k) {
        image.rays[k] = rec.camera.CamFromImg(image.keypoints[k]).hnormalized();
      }
    }
  });
}

double ReprojectionError(const Reconstruction& rec, int image, int keypoint, const Eigen::Vector3d& x_in_world) {
  const RefineImage& im = rec.images[image];
  const Eigen::Vector3d x_in_cam = im.cam_from_world * x_in_world;
  if (x_in_cam.z() <= 1e-9) return std::numeric_limits<double>::infinity();
  return (rec.camera.ImgFromCam(x_in_cam) - im.keypoints[keypoint]).norm();
}

}  // namespace mavis
