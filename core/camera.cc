#include "core/camera.h"

#include <cmath>

#include <Eigen/LU>

#include "core/error.h"

namespace mavis {

std::string CameraModelName(CameraModel model) {
  switch (model) {
    case CameraModel::kSimplePinhole: return "SIMPLE_PINHOLE";
    case CameraModel::kPinhole: return "PINHOLE";
    case CameraModel::kSimpleRadial: return "SIMPLE_RADIAL";
    case CameraModel::kRadial: return "RADIAL";
    case CameraModel::kOpenCV: return "OPENCV";
    case CameraModel::kFullOpenCV: return "FULL_OPENCV";
  }
  return "UNKNOWN";
}

CameraModel CameraModelFromName(const std::string& name) {
  for (CameraModel m : {CameraModel::kSimplePinhole, CameraModel::kPinhole, CameraModel::kSimpleRadial,
                        CameraModel::kRadial, CameraModel::kOpenCV, CameraModel::kFullOpenCV}) {
    if (CameraModelName(m) == name) return m;
  }
  ThrowInput("unsupported camera model '{}' (supported: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV)", name);
}

CameraModel CameraModelFromId(int id) {
  if (id < 0 || id > 6 || id == 5) ThrowInput("unsupported camera model id {}", id);
  return static_cast<CameraModel>(id);
}

int CameraModelNumParams(CameraModel model) {
  switch (model) {
    case CameraModel::kSimplePinhole: return 3;
    case CameraModel::kPinhole: return 4;
    case CameraModel::kSimpleRadial: return 4;
    case CameraModel::kRadial: return 5;
    case CameraModel::kOpenCV: return 8;
    case CameraModel::kFullOpenCV: return 12;
  }
  return 0;
}

Camera Camera::Pinhole(int width, int height, double fx, double fy, double cx, double cy) {
  return Camera{CameraModel::kPinhole, width, height, {fx, fy, cx, cy}};
}

Camera Camera::OpenCV(int width, int height, double fx, double fy, double cx, double cy, double k1, double k2,
                      double p1, double p2, double k3) {
  if (k3 == 0.0) return Camera{CameraModel::kOpenCV, width, height, {fx, fy, cx, cy, k1, k2, p1, p2}};
  return Camera{CameraModel::kFullOpenCV, width, height, {fx, fy, cx, cy, k1, k2, p1, p2, k3, 0, 0, 0}};
}

static bool SingleFocal(CameraModel m) {
  return m == CameraModel::kSimplePinhole || m == CameraModel::kSimpleRadial || m == CameraModel::kRadial;
}

double Camera::fx() const { return params.at(0); }
double Camera::fy() const { return SingleFocal(model) ? params.at(0) : params.at(1); }
double Camera::cx() const { return SingleFocal(model) ? params.at(1) : params.at(2); }
double Camera::cy() const { return SingleFocal(model) ? params.at(2) : params.at(3); }

Distortion8 Camera::distortion() const {
  Distortion8 d{};
  switch (model) {
    case CameraModel::kSimplePinhole:
    case CameraModel::kPinhole: break;
    case CameraModel::kSimpleRadial: d[0] = params.at(3); break;
    case CameraModel::kRadial: d[0] = params.at(3); d[1] = params.at(4); break;
    case CameraModel::kOpenCV:
      for (int i = 0; i < 4; ++i) d[i] = params.at(4 + i);
      break;
    case CameraModel::kFullOpenCV:
      for (int i = 0; i < 8; ++i) d[i] = params.at(4 + i);
      break;
  }
  return d;
}

bool Camera::HasDistortion() const {
  for (double v : distortion()) {
    if (v != 0.0) return true;
  }
  return false;
}

Eigen::Matrix3d Camera::K() const {
  Eigen::Matrix3d k = Eigen::Matrix3d::Identity();
  k(0, 0) = fx();
  k(1, 1) = fy();
  k(0, 2) = cx();
  k(1, 2) = cy();
  return k;
}

void Camera::Check(const std::string& where) const {
  const int expected = CameraModelNumParams(model);
  MAVIS_CHECK_INPUT(static_cast<int>(params.size()) == expected, "{}: model {} takes {} parameters, got {}", where,
                    CameraModelName(model), expected, params.size());
  MAVIS_CHECK_INPUT(width > 0 && height > 0, "{}: image size {}x{} must be positive", where, width, height);
  for (double p : params) MAVIS_CHECK_INPUT(std::isfinite(p), "{}: parameter {} is not finite", where, p);
  MAVIS_CHECK_INPUT(fx() > 0 && fy() > 0, "{}: focal length {} {} must be positive", where, fx(), fy());
}

Eigen::Vector2d Camera::ImgFromCam(const Eigen::Vector3d& x_in_cam) const {
  const double x = x_in_cam.x() / x_in_cam.z();
  const double y = x_in_cam.y() / x_in_cam.z();
  const Distortion8 d = distortion();
  double xd = x, yd = y;
  DistortNormalized(d.data(), x, y, &xd, &yd);
  return {fx() * xd + cx(), fy() * yd + cy()};
}

Eigen::Vector3d Camera::CamFromImg(const Eigen::Vector2d& pixel) const {
  const double xd = (pixel.x() - cx()) / fx();
  const double yd = (pixel.y() - cy()) / fy();
  if (!HasDistortion()) return {xd, yd, 1.0};
  // Newton iterations with a numeric Jacobian: converges in a few steps for real lenses.
  const Distortion8 d = distortion();
  Eigen::Vector2d u(xd, yd);
  for (int iter = 0; iter < 50; ++iter) {
    Eigen::Vector2d f;
    DistortNormalized(d.data(), u.x(), u.y(), &f.x(), &f.y());
    const Eigen::Vector2d residual = f - Eigen::Vector2d(xd, yd);
    if (residual.squaredNorm() < 1e-24) break;
    constexpr double kStep = 1e-7;
    Eigen::Matrix2d J;
    for (int c = 0; c < 2; ++c) {
      Eigen::Vector2d v = u;
      v[c] += kStep;
      Eigen::Vector2d fv;
      DistortNormalized(d.data(), v.x(), v.y(), &fv.x(), &fv.y());
      J.col(c) = (fv - f) / kStep;
    }
    u -= J.inverse() * residual;
  }
  return {u.x(), u.y(), 1.0};
}

}  // namespace mavis
