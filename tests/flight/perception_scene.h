// A small labelled hall for the perception tests: floor, ceiling, outer and inner walls,
// free-standing round and square columns, a pilaster, a column in clutter, clutter boxes.
#pragma once

#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>
#include <vector>

#include <Eigen/Core>

#include "datasets/point_cloud.h"

namespace mavis::test {

class SceneBuilder {
 public:
  explicit SceneBuilder(unsigned seed, double spacing = 0.05, double noise = 0.02)
      : rng_(seed), spacing_(spacing), noise_(noise) {}

  // Rectangle corner + two edge vectors, sampled on a jittered grid.
  void Rect(const Eigen::Vector3d& corner, const Eigen::Vector3d& a, const Eigen::Vector3d& b, std::uint8_t label,
            std::int32_t instance) {
    const int na = std::max(1, static_cast<int>(a.norm() / spacing_)), nb = std::max(1, static_cast<int>(b.norm() / spacing_));
    for (int i = 0; i < na; ++i) {
      for (int j = 0; j < nb; ++j) Add(corner + a * ((i + uniform_(rng_)) / na) + b * ((j + uniform_(rng_)) / nb), label, instance);
    }
  }
  // Axis-aligned box surface without its bottom face.
  void Box(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, std::uint8_t label, std::int32_t instance,
           bool top = true) {
    const Eigen::Vector3d d = hi - lo, x(d.x(), 0, 0), y(0, d.y(), 0), z(0, 0, d.z());
    Rect(lo, x, z, label, instance), Rect(lo + y, x, z, label, instance);
    Rect(lo, y, z, label, instance), Rect(lo + x, y, z, label, instance);
    if (top) Rect(lo + z, x, y, label, instance);
  }
  void Cylinder(const Eigen::Vector2d& centre, double radius, double z0, double z1, std::uint8_t label,
                std::int32_t instance) {
    const int nc = static_cast<int>(2 * std::numbers::pi * radius / spacing_), nz = static_cast<int>((z1 - z0) / spacing_);
    for (int i = 0; i < nc; ++i) {
      for (int j = 0; j < nz; ++j) {
        const double t = 2 * std::numbers::pi * (i + uniform_(rng_)) / nc;
        Add({centre.x() + radius * std::cos(t), centre.y() + radius * std::sin(t), z0 + (z1 - z0) * (j + uniform_(rng_)) / nz},
            label, instance);
      }
    }
  }
  void Add(const Eigen::Vector3d& p, std::uint8_t label, std::int32_t instance) {
    cloud.points.push_back((p + Eigen::Vector3d(gauss_(rng_), gauss_(rng_), gauss_(rng_)) * noise_).cast<float>());
    cloud.label.push_back(label);
    cloud.instance.push_back(instance);
  }

  LabelledCloud cloud;

 private:
  std::mt19937 rng_;
  std::uniform_real_distribution<double> uniform_{0.0, 1.0};
  std::normal_distribution<double> gauss_{0.0, 1.0};
  double spacing_, noise_;
};

enum SceneLabel : std::uint8_t { kOther = 0, kGround = 1, kRoof = 2, kWall = 3, kColumn = 4 };

// 24 x 14 x 5 m hall. Instances: 0 floor, 1 ceiling, 10-13 outer walls, 14 inner wall (two faces,
// 0.2 m thick), 20 round column, 21 square column, 22 pilaster on wall 10, 23 column in clutter.
inline LabelledCloud MakeHall(unsigned seed) {
  SceneBuilder s(seed);
  const double L = 24, W = 14, H = 5;
  s.Rect({0, 0, 0}, {L, 0, 0}, {0, W, 0}, kGround, 0);
  s.Rect({0, 0, H}, {L, 0, 0}, {0, W, 0}, kRoof, 1);
  s.Rect({0, 0, 0}, {L, 0, 0}, {0, 0, H}, kWall, 10);
  s.Rect({0, W, 0}, {L, 0, 0}, {0, 0, H}, kWall, 11);
  s.Rect({0, 0, 0}, {0, W, 0}, {0, 0, H}, kWall, 12);
  s.Rect({L, 0, 0}, {0, W, 0}, {0, 0, H}, kWall, 13);
  // Inner wall along y at x = 16, from y = 4 to 14, both faces and its end.
  s.Rect({16.0, 4, 0}, {0, 10, 0}, {0, 0, H}, kWall, 14);
  s.Rect({16.2, 4, 0}, {0, 10, 0}, {0, 0, H}, kWall, 14);
  s.Rect({16.0, 4, 0}, {0.2, 0, 0}, {0, 0, H}, kWall, 14);
  s.Cylinder({5, 7}, 0.3, 0, H, kColumn, 20);
  s.Box({9.75, 6.75, 0}, {10.25, 7.25, H}, kColumn, 21, false);
  // Pilaster 0.6 x 0.4 against wall 10 (y = 0): three visible faces.
  s.Rect({12.0, 0, 0}, {0, 0.4, 0}, {0, 0, H}, kColumn, 22);
  s.Rect({12.6, 0, 0}, {0, 0.4, 0}, {0, 0, H}, kColumn, 22);
  s.Rect({12.0, 0.4, 0}, {0.6, 0, 0}, {0, 0, H}, kColumn, 22);
  // Column at (5, 11) with crates stacked against it.
  s.Box({4.75, 10.75, 0}, {5.25, 11.25, H}, kColumn, 23, false);
  s.Box({5.25, 10.6, 0}, {6.4, 11.6, 1.2}, kOther, -1);
  s.Box({3.8, 10.2, 0}, {4.75, 11.0, 0.8}, kOther, -1);
  // Free clutter.
  s.Box({19, 2, 0}, {21, 3, 1.5}, kOther, -1);
  s.Box({7, 2, 0}, {8, 3, 1.0}, kOther, -1);
  return std::move(s.cloud);
}

}  // namespace mavis::test
