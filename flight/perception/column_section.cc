#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include <Eigen/Dense>

#include "core/error.h"
#include "flight/perception/segment.h"

namespace mavis {
namespace {

// Distance of q to the boundary of an axis-aligned rectangle [lo, hi] (inside or outside).
double RectangleBoundaryDistance(const Eigen::Vector2d& q, const Eigen::Vector2d& lo, const Eigen::Vector2d& hi) {
  const bool inside = (q.array() >= lo.array()).all() && (q.array() <= hi.array()).all();
  if (inside) return std::min({q.x() - lo.x(), hi.x() - q.x(), q.y() - lo.y(), hi.y() - q.y()});
  const Eigen::Vector2d d = (lo - q).cwiseMax(q - hi).cwiseMax(0.0);
  return d.norm();
}

}  // namespace

ColumnSection FitColumnSection(const std::vector<Eigen::Vector2d>& xy) {
  MAVIS_CHECK_INPUT(xy.size() >= 3, "column section: needs at least 3 points, got {}", xy.size());
  // Subsample evenly: the fit needs a few thousand points, not every one.
  const std::size_t stride = std::max<std::size_t>(1, xy.size() / 4000);
  std::vector<Eigen::Vector2d> p;
  for (std::size_t i = 0; i < xy.size(); i += stride) p.push_back(xy[i]);
  const double n = static_cast<double>(p.size());

  ColumnSection s;
  // Circle: x^2 + y^2 = a x + b y + c (Kasa), residual |r_i - r| measured geometrically.
  Eigen::MatrixXd a(p.size(), 3);
  Eigen::VectorXd b(p.size());
  for (std::size_t i = 0; i < p.size(); ++i) {
    a.row(i) << p[i].x(), p[i].y(), 1.0;
    b(i) = p[i].squaredNorm();
  }
  const Eigen::Vector3d abc = a.colPivHouseholderQr().solve(b);
  const Eigen::Vector2d circle_centre(abc(0) / 2, abc(1) / 2);
  const double radius = std::sqrt(std::max(0.0, abc(2) + circle_centre.squaredNorm()));
  double circle_ss = 0.0;
  for (const auto& q : p) circle_ss += std::pow((q - circle_centre).norm() - radius, 2);
  s.circle_rms = std::isfinite(circle_ss) ? std::sqrt(circle_ss / n) : std::numeric_limits<double>::infinity();

  // Rectangle: the minimum-area bounding box over yaw in 0.5 degree steps, then the residual
  // to its outline. A coarse search is plenty for footprints well under 2 m.
  double best_area = std::numeric_limits<double>::infinity();
  Eigen::Vector2d best_lo, best_hi;
  for (int k = 0; k < 180; ++k) {
    const double yaw = k * std::numbers::pi / 360.0;
    const Eigen::Vector2d u(std::cos(yaw), std::sin(yaw)), v(-std::sin(yaw), std::cos(yaw));
    Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
    for (const auto& q : p) {
      const Eigen::Vector2d r(q.dot(u), q.dot(v));
      lo = lo.cwiseMin(r), hi = hi.cwiseMax(r);
    }
    const double area = (hi - lo).prod();
    if (area < best_area) best_area = area, best_lo = lo, best_hi = hi, s.yaw = yaw;
  }
  const Eigen::Vector2d u(std::cos(s.yaw), std::sin(s.yaw)), v(-std::sin(s.yaw), std::cos(s.yaw));
  // Each side sits at the median of the points near it, not at the noisiest extreme.
  std::vector<Eigen::Vector2d> r;
  for (const auto& q : p) r.emplace_back(q.dot(u), q.dot(v));
  for (int axis = 0; axis < 2; ++axis) {
    const double band = std::max(0.03, 0.15 * (best_hi(axis) - best_lo(axis)));
    std::vector<double> low, high;
    for (const auto& q : r) {
      if (q(axis) < best_lo(axis) + band) low.push_back(q(axis));
      if (q(axis) > best_hi(axis) - band) high.push_back(q(axis));
    }
    auto median = [](std::vector<double>& x) {
      std::nth_element(x.begin(), x.begin() + x.size() / 2, x.end());
      return x[x.size() / 2];
    };
    const double l = median(low), h = median(high);
    if (h > l) best_lo(axis) = l, best_hi(axis) = h;
  }
  double rect_ss = 0.0;
  for (const auto& q : p) rect_ss += std::pow(RectangleBoundaryDistance({q.dot(u), q.dot(v)}, best_lo, best_hi), 2);
  s.rectangle_rms = std::sqrt(rect_ss / n);

  s.round = s.circle_rms < s.rectangle_rms;
  if (s.round) {
    s.centre = circle_centre;
    s.width = s.depth = 2 * radius;
    s.yaw = 0.0;
  } else {
    const Eigen::Vector2d mid = 0.5 * (best_lo + best_hi);
    s.centre = mid.x() * u + mid.y() * v;
    s.width = best_hi.x() - best_lo.x();
    s.depth = best_hi.y() - best_lo.y();
  }
  return s;
}

}  // namespace mavis
