// A short simulated flight for the localisation tests: the capture tests' 20 x 12 x 5 m hall,
// the body circling its column at 0.5 m/s with a slow climb and descent.
#pragma once

#include <cmath>
#include <vector>

#include "capture/trajectory.h"
#include "tests/capture/test_scenes.h"

namespace mavis::testing {

// world_from_body over [0, seconds]: a 2.5 m circle around (10, 6), facing the column, z 2 ± 0.3 m.
inline Trajectory CircleAroundColumn(double seconds) {
  std::vector<double> times;
  std::vector<Rigid3d> poses;
  for (double t = 0; t <= seconds + 1e-9; t += 0.05) {
    const double a = 0.2 * t;  // rad: 0.5 m/s on a 2.5 m radius
    const Eigen::Vector3d p(10 + 2.5 * std::cos(a), 6 + 2.5 * std::sin(a), 2.0 + 0.3 * std::sin(0.5 * t));
    const double yaw = a + M_PI;  // body x towards the column
    const Eigen::Quaterniond q(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(0.05 * std::sin(0.7 * t), Eigen::Vector3d::UnitX()));
    times.push_back(t);
    poses.push_back({q, p});
  }
  return Trajectory(std::move(times), std::move(poses));
}

}  // namespace mavis::testing
