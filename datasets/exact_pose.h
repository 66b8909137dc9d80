// Pose rounding that lets a pose survive format conversions bit for bit (byte-stable import/export).
#pragma once

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

namespace mavis {

// `q` itself when its squared norm is within 1e-10 of one (so written quaternions read back
// unchanged, including those rounded by RoundedRotation), else q normalised.
inline Eigen::Quaterniond KeepUnit(const Eigen::Quaterniond& q) {
  return std::abs(q.squaredNorm() - 1.0) <= 1e-10 ? q : q.normalized();
}

// Converting a pose to another format and back (quaternion -> matrix -> quaternion, or
// inverting it twice) is exact only up to rounding. Snapping the result onto a grid far
// coarser than that rounding (1e-12 for quaternion components, 1e-9 m for translations)
// makes a second conversion land on the same grid point, so import -> export -> import gives
// identical bits. For rotations the three smaller components are snapped and the largest is
// derived from them, positive, so the quaternion stays unit to 1e-16 and its sign is fixed.
inline Eigen::Quaterniond RoundedRotation(const Eigen::Quaterniond& q) {
  const Eigen::Quaterniond n = q.normalized();
  double c[4] = {n.w(), n.x(), n.y(), n.z()};
  int largest = 0;
  for (int i = 1; i < 4; ++i) {
    if (std::abs(c[i]) > std::abs(c[largest])) largest = i;
  }
  const double sign = c[largest] < 0 ? -1.0 : 1.0;
  double rest = 1.0;
  for (int i = 0; i < 4; ++i) {
    if (i == largest) continue;
    c[i] = std::round(sign * c[i] * 1e12) / 1e12 + 0.0;  // + 0.0 turns -0 into 0
    rest -= c[i] * c[i];
  }
  c[largest] = std::sqrt(std::max(rest, 0.0));
  return Eigen::Quaterniond(c[0], c[1], c[2], c[3]);
}

inline Eigen::Vector3d RoundedTranslation(const Eigen::Vector3d& t) {
  return ((t * 1e9).array().round() / 1e9).matrix() + Eigen::Vector3d::Zero();
}

}  // namespace mavis
