#include "splatting/rasterizer.h"

#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "core/camera.h"
#include "tests/splatting/test_scene.h"

namespace mavis {
namespace {

using testing::RandomGaussians;
using testing::TestCamera;

// L = sum_i w_i image_i for fixed random weights: a loss whose image gradient is w.
double WeightedSum(const GaussiansT<double>& m, const RasterCamera& cam, int degree, const std::vector<double>& w) {
  RasterState<double> state;
  std::vector<double> image(w.size());
  const double bg[3] = {0.2, 0.3, 0.4};
  RasterizeForward(m, cam, degree, bg, &state, image.data());
  double sum = 0;
  for (std::size_t i = 0; i < w.size(); ++i) sum += w[i] * image[i];
  return sum;
}

class GradientCheck : public ::testing::TestWithParam<int> {};

TEST_P(GradientCheck, EveryParameterMatchesCentralDifferences) {
  const int degree = GetParam();
  const RasterCamera cam = TestCamera(72, 56, 60);
  GaussiansT<double> m = RandomGaussians<double>(8, 7 + degree);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<double> w(3 * cam.width * cam.height);
  for (double& v : w) v = u(rng);

  RasterState<double> state;
  std::vector<double> image(w.size());
  const double bg[3] = {0.2, 0.3, 0.4};
  RasterizeForward(m, cam, degree, bg, &state, image.data());
  ASSERT_EQ(state.NumVisible(), m.size());
  GaussiansT<double> grads;
  grads.Resize(m.size());
  grads.SetZero();
  RasterizeBackward(m, cam, w.data(), &state, &grads);

  const char* names[] = {"means", "log_scales", "rotations", "opacities", "sh_dc", "sh_rest"};
  std::vector<std::vector<double>*> params, analytic;
  m.ForEachGroup([&](std::vector<double>& v, int) { params.push_back(&v); });
  grads.ForEachGroup([&](std::vector<double>& v, int) { analytic.push_back(&v); });
  const double h = 1e-6;
  for (std::size_t group = 0; group < params.size(); ++group) {
    double max_err = 0;
    int checked = 0;
    for (std::size_t j = 0; j < params[group]->size(); ++j) {
      if (group == 5 && (j % 15) >= static_cast<std::size_t>((degree + 1) * (degree + 1) - 1)) {
        EXPECT_EQ((*analytic[group])[j], 0.0);  // coefficients above the active degree
        continue;
      }
      double& p = (*params[group])[j];
      const double saved = p;
      p = saved + h;
      const double plus = WeightedSum(m, cam, degree, w);
      p = saved - h;
      const double minus = WeightedSum(m, cam, degree, w);
      p = saved;
      const double numeric = (plus - minus) / (2 * h);
      const double a = (*analytic[group])[j];
      const double err = std::abs(a - numeric) / std::max(1.0, std::abs(numeric));
      max_err = std::max(max_err, err);
      ++checked;
      EXPECT_LT(err, 1e-4) << names[group] << "[" << j << "] analytic " << a << " numeric " << numeric;
    }
    if (group != 5 || degree > 0) {
      EXPECT_GT(checked, 0) << names[group];
    }
  }
}

INSTANTIATE_TEST_SUITE_P(ShDegrees, GradientCheck, ::testing::Values(0, 1, 2, 3));

TEST(Rasterizer, PoseGradientMatchesCentralDifferences) {
  // Gradient with respect to cam_from_world <- PoseExp(xi) cam_from_world (translation, rotation).
  RasterCamera cam = TestCamera(72, 56, 60);
  cam.cam_from_world = Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, 1, 0.1).normalized())),
                               Eigen::Vector3d(0.2, -0.1, 4));
  const GaussiansT<double> m = RandomGaussians<double>(12, 17, 0.8, 0.15, 0.2);
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<double> w(3 * cam.width * cam.height);
  for (double& v : w) v = u(rng);
  for (int degree : {0, 3}) {
    RasterState<double> state;
    std::vector<double> image(w.size());
    const double bg[3] = {0.2, 0.3, 0.4};
    RasterizeForward(m, cam, degree, bg, &state, image.data());
    ASSERT_GT(state.NumVisible(), 8u);
    GaussiansT<double> grads;
    grads.Resize(m.size());
    grads.SetZero();
    double analytic[6];
    RasterizeBackward(m, cam, w.data(), &state, &grads, analytic);
    // A pose step moves every Gaussian at once, so at h = 1e-6 some pixel already crosses the
    // 1/255 alpha cut-off (a jump of ~1e-3 in the loss); 1e-7 stays clear of it on this scene.
    const double h = 1e-7;
    for (int k = 0; k < 6; ++k) {
      double xi[6] = {0, 0, 0, 0, 0, 0};
      RasterCamera moved = cam;
      xi[k] = h;
      moved.cam_from_world = PoseExp(xi) * cam.cam_from_world;
      const double plus = WeightedSum(m, moved, degree, w);
      xi[k] = -h;
      moved.cam_from_world = PoseExp(xi) * cam.cam_from_world;
      const double minus = WeightedSum(m, moved, degree, w);
      const double numeric = (plus - minus) / (2 * h);
      EXPECT_LT(std::abs(analytic[k] - numeric) / std::max(1.0, std::abs(numeric)), 1e-4)
          << "degree " << degree << " pose[" << k << "] analytic " << analytic[k] << " numeric " << numeric;
    }
  }
}

TEST(Rasterizer, SkippingHigherShLeavesTheOtherGradients) {
  const RasterCamera cam = TestCamera(64, 48, 50);
  const Gaussians m = RandomGaussians<float>(30, 9);
  std::vector<float> image(3 * 64 * 48), w(image.size(), 0.01f);
  RasterState<float> state;
  const float bg[3] = {0, 0, 0};
  RasterizeForward(m, cam, 3, bg, &state, image.data());
  Gaussians all, skip;
  all.Resize(m.size()), all.SetZero(), skip.Resize(m.size()), skip.SetZero();
  skip.sh_rest.clear();
  RasterizeBackward(m, cam, w.data(), &state, &all);
  RasterizeBackward(m, cam, w.data(), &state, &skip);
  EXPECT_TRUE(skip.sh_rest.empty());
  EXPECT_EQ(all.means, skip.means);
  EXPECT_EQ(all.sh_dc, skip.sh_dc);
  EXPECT_EQ(all.rotations, skip.rotations);
}

TEST(Rasterizer, FloatPathMatchesDoublePath) {
  const RasterCamera cam = TestCamera(100, 70, 80);
  const GaussiansT<double> md = RandomGaussians<double>(40, 11);
  const Gaussians mf = md.Cast<float>();
  const std::size_t hw = 100 * 70;
  std::vector<double> imd(3 * hw), wd(3 * hw);
  std::vector<float> imf(3 * hw), wf(3 * hw);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  for (std::size_t i = 0; i < wd.size(); ++i) wd[i] = u(rng), wf[i] = float(wd[i]);
  RasterState<double> sd;
  RasterState<float> sf;
  const double bgd[3] = {0, 0, 0};
  const float bgf[3] = {0, 0, 0};
  RasterizeForward(md, cam, 3, bgd, &sd, imd.data());
  RasterizeForward(mf, cam, 3, bgf, &sf, imf.data());
  for (std::size_t i = 0; i < imd.size(); ++i) ASSERT_NEAR(imd[i], imf[i], 2e-4) << i;
  GaussiansT<double> gd;
  Gaussians gf;
  gd.Resize(md.size()), gd.SetZero(), gf.Resize(md.size()), gf.SetZero();
  RasterizeBackward(md, cam, wd.data(), &sd, &gd);
  RasterizeBackward(mf, cam, wf.data(), &sf, &gf);
  for (std::size_t i = 0; i < gd.means.size(); ++i) {
    EXPECT_NEAR(gd.means[i], gf.means[i], 2e-3 * std::max(1.0, std::abs(gd.means[i])));
  }
  for (std::size_t i = 0; i < gd.opacities.size(); ++i) {
    EXPECT_NEAR(gd.opacities[i], gf.opacities[i], 2e-3 * std::max(1.0, std::abs(gd.opacities[i])));
  }
}

TEST(Rasterizer, SingleGaussianRendersWhereTheProjectionPredicts) {
  RasterCamera cam = TestCamera(128, 96, 100);
  cam.cam_from_world = Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitY())), Eigen::Vector3d(0.1, -0.05, 3));
  const Eigen::Vector3d x_in_world(0.3, 0.2, 0.1);
  Gaussians m;
  m.Resize(1);
  for (int k = 0; k < 3; ++k) m.means[k] = float(x_in_world[k]), m.log_scales[k] = std::log(0.03f), m.sh_dc[k] = 1.0f;
  m.rotations = {1, 0, 0, 0};
  m.opacities[0] = 0.0f;
  std::fill(m.sh_rest.begin(), m.sh_rest.end(), 0.0f);
  RasterState<float> state;
  std::vector<float> image(3 * 128 * 96);
  const float bg[3] = {0, 0, 0};
  RasterizeForward(m, cam, 0, bg, &state, image.data());
  const Camera camera = Camera::Pinhole(128, 96, cam.fx, cam.fy, cam.cx, cam.cy);
  const Eigen::Vector2d predicted = camera.ImgFromCam(cam.cam_from_world * x_in_world);
  double sum = 0, sx = 0, sy = 0, peak = 0;
  int peak_x = -1, peak_y = -1;
  for (int y = 0; y < 96; ++y)
    for (int x = 0; x < 128; ++x) {
      const double v = image[y * 128 + x];
      sum += v, sx += v * x, sy += v * y;
      if (v > peak) peak = v, peak_x = x, peak_y = y;
    }
  ASSERT_GT(sum, 0);
  EXPECT_NEAR(sx / sum, predicted.x(), 0.05);
  EXPECT_NEAR(sy / sum, predicted.y(), 0.05);
  EXPECT_EQ(peak_x, static_cast<int>(std::lround(predicted.x())));
  EXPECT_EQ(peak_y, static_cast<int>(std::lround(predicted.y())));
  // Opacity 0.5 times SH DC 1 -> colour C0 + 0.5 at the centre.
  // (the nearest pixel centre may sit up to half a pixel off the peak).
  EXPECT_LE(peak, 0.5 * (0.28209479 + 0.5) + 1e-4);
  EXPECT_GT(peak, 0.8 * 0.5 * (0.28209479 + 0.5));
}

TEST(Rasterizer, CameraBehindEveryGaussianRendersBackground) {
  RasterCamera cam = TestCamera(32, 32, 30);
  cam.cam_from_world.translation = Eigen::Vector3d(0, 0, -4);  // everything behind
  const Gaussians m = RandomGaussians<float>(20, 1);
  RasterState<float> state;
  std::vector<float> image(3 * 32 * 32);
  const float bg[3] = {0.1f, 0.2f, 0.3f};
  RasterizeForward(m, cam, 0, bg, &state, image.data());
  EXPECT_EQ(state.NumVisible(), 0u);
  EXPECT_FLOAT_EQ(image[0], 0.1f);
  EXPECT_FLOAT_EQ(image[2 * 32 * 32], 0.3f);
}

}  // namespace
}  // namespace mavis
