// Camera models in COLMAP's naming: pinhole intrinsics plus OpenCV radial-tangential distortion.
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace mavis {

// Ids follow COLMAP's so binary models round-trip.
enum class CameraModel : int {
  kSimplePinhole = 0,  // f cx cy
  kPinhole = 1,        // fx fy cx cy
  kSimpleRadial = 2,   // f cx cy k
  kRadial = 3,         // f cx cy k1 k2
  kOpenCV = 4,         // fx fy cx cy k1 k2 p1 p2
  kFullOpenCV = 6,     // fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6
};

std::string CameraModelName(CameraModel model);
// Throws InputError naming `name` when it is not one of the models above.
CameraModel CameraModelFromName(const std::string& name);
CameraModel CameraModelFromId(int id);
int CameraModelNumParams(CameraModel model);

// The distortion of every model, as OpenCV's rational model: k1 k2 p1 p2 k3 k4 k5 k6.
using Distortion8 = std::array<double, 8>;

// Maps normalised undistorted coordinates (x/z, y/z) to distorted ones; templated for Ceres.
template <typename T>
void DistortNormalized(const T* d, const T& x, const T& y, T* xd, T* yd) {
  const T r2 = x * x + y * y;
  const T radial = (T(1) + r2 * (d[0] + r2 * (d[1] + r2 * d[4]))) / (T(1) + r2 * (d[5] + r2 * (d[6] + r2 * d[7])));
  *xd = x * radial + T(2) * d[2] * x * y + d[3] * (r2 + T(2) * x * x);
  *yd = y * radial + d[2] * (r2 + T(2) * y * y) + T(2) * d[3] * x * y;
}

struct Camera {
  CameraModel model = CameraModel::kPinhole;
  int width = 0;
  int height = 0;
  std::vector<double> params;  // in the model's order, as COLMAP stores them

  static Camera Pinhole(int width, int height, double fx, double fy, double cx, double cy);
  // OpenCV's 5-coefficient camera (k1 k2 p1 p2 k3), stored as FULL_OPENCV when k3 != 0.
  static Camera OpenCV(int width, int height, double fx, double fy, double cx, double cy,
                       double k1, double k2, double p1, double p2, double k3 = 0.0);

  double fx() const;
  double fy() const;
  double cx() const;
  double cy() const;
  Distortion8 distortion() const;
  bool HasDistortion() const;
  Eigen::Matrix3d K() const;

  // Throws InputError (prefixed with `where`) on a wrong parameter count, size or focal length.
  void Check(const std::string& where = "camera") const;

  // Pixel of a point in the camera frame (OpenCV axes; z must be positive).
  Eigen::Vector2d ImgFromCam(const Eigen::Vector3d& x_in_cam) const;
  // Normalised undistorted ray (x, y, 1) of a pixel; inverts the distortion iteratively.
  Eigen::Vector3d CamFromImg(const Eigen::Vector2d& pixel) const;
};

}  // namespace mavis
