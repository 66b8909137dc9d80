// Small seeded scenes shared by the splatting tests.
#pragma once

#include <cmath>
#include <random>

#include "splatting/gaussians.h"
#include "splatting/rasterizer.h"

namespace mavis::testing {

// A camera at (0, 0, -4) looking along +z at the origin.
inline RasterCamera TestCamera(int width, int height, double focal) {
  RasterCamera cam;
  cam.width = width, cam.height = height;
  cam.fx = cam.fy = focal;
  cam.cx = width / 2.0 - 0.5, cam.cy = height / 2.0 - 0.5;
  cam.cam_from_world.translation = Eigen::Vector3d(0, 0, 4);
  return cam;
}

// n random Gaussians around the origin (radius `spread`), SH up to degree 3.
template <typename T>
GaussiansT<T> RandomGaussians(int n, unsigned seed, double spread = 0.8, double scale = 0.15, double sh_rest = 0.1) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> normal(0, 1);
  GaussiansT<T> m;
  m.Resize(n);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      m.means[3 * i + k] = T(spread * u(rng));
      m.log_scales[3 * i + k] = T(std::log(scale * (0.5 + 0.5 * (u(rng) + 1))));
      m.sh_dc[3 * i + k] = T(0.8 * u(rng));
    }
    for (int k = 0; k < 4; ++k) m.rotations[4 * i + k] = T(normal(rng));
    m.opacities[i] = T(0.8 * u(rng));
    for (int k = 0; k < 45; ++k) m.sh_rest[45 * i + k] = T(sh_rest * u(rng));
  }
  return m;
}

}  // namespace mavis::testing

#include <memory>

#include "splatting/trainer.h"

namespace mavis::testing {

// A camera on a circle of `radius` around the origin at height `z`, looking at the origin.
inline Rigid3d OrbitCamFromWorld(double angle, double radius, double z) {
  const Eigen::Vector3d c(radius * std::cos(angle), radius * std::sin(angle), z);
  const Eigen::Vector3d fwd = (-c).normalized();
  const Eigen::Vector3d right = fwd.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d down = fwd.cross(right);
  Eigen::Matrix3d world_from_cam;
  world_from_cam << right, down, fwd;
  const Eigen::Quaterniond q(world_from_cam);
  return Rigid3d(q, c).Inverse();
}

// Views of `truth` rendered from an orbit: the ground truth of a training run.
inline TrainingData SyntheticData(const Gaussians& truth, int views, int width, int height, double focal = 0) {
  TrainingData data;
  for (int i = 0; i < views; ++i) {
    TrainingView v;
    v.name = "view" + std::to_string(i);
    v.camera = TestCamera(width, height, focal > 0 ? focal : width);
    v.camera.cam_from_world = OrbitCamFromWorld(2 * M_PI * i / views, 3.0, 0.8 * std::sin(3.0 * i));
    auto image = std::make_shared<std::vector<float>>(3 * width * height);
    RasterState<float> state;
    const float bg[3] = {0, 0, 0};
    RasterizeForward(truth, v.camera, 3, bg, &state, image->data());
    v.load_image = [image](std::vector<float>* out) { *out = *image; };
    data.views.push_back(std::move(v));
  }
  return data;
}

}  // namespace mavis::testing
