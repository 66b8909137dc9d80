#include "splatting/loss.h"

#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace mavis {
namespace {

std::vector<double> RandomImage(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<double> v(n);
  for (double& x : v) x = u(rng);
  return v;
}

TEST(Ssim, IdenticalImagesScoreOne) {
  const std::vector<double> x = RandomImage(3 * 20 * 17, 1);
  SsimWorkspace<double> ws;
  EXPECT_NEAR(Ssim(x.data(), x.data(), 20, 17, 3, &ws), 1.0, 1e-12);
}

TEST(Ssim, GradientMatchesCentralDifferences) {
  const int w = 19, h = 15;
  std::vector<double> x = RandomImage(3 * w * h, 2);
  const std::vector<double> y = RandomImage(3 * w * h, 3);
  SsimWorkspace<double> ws;
  std::vector<double> grad(x.size());
  Ssim(x.data(), y.data(), w, h, 3, &ws, grad.data());
  const double step = 1e-6;
  for (std::size_t i = 0; i < x.size(); i += 7) {
    const double saved = x[i];
    x[i] = saved + step;
    const double plus = Ssim(x.data(), y.data(), w, h, 3, &ws);
    x[i] = saved - step;
    const double minus = Ssim(x.data(), y.data(), w, h, 3, &ws);
    x[i] = saved;
    EXPECT_NEAR(grad[i], (plus - minus) / (2 * step), 1e-8) << i;
  }
}

TEST(PhotometricLoss, GradientMatchesCentralDifferences) {
  const int w = 16, h = 13;
  std::vector<double> x = RandomImage(3 * w * h, 4);
  const std::vector<double> y = RandomImage(3 * w * h, 5);
  SsimWorkspace<double> ws;
  std::vector<double> grad(x.size()), scratch(x.size());
  PhotometricLoss(x.data(), y.data(), w, h, 0.2, &ws, grad.data());
  const double step = 1e-7;
  for (std::size_t i = 0; i < x.size(); i += 5) {
    const double saved = x[i];
    x[i] = saved + step;
    const double plus = PhotometricLoss(x.data(), y.data(), w, h, 0.2, &ws, scratch.data());
    x[i] = saved - step;
    const double minus = PhotometricLoss(x.data(), y.data(), w, h, 0.2, &ws, scratch.data());
    x[i] = saved;
    EXPECT_NEAR(grad[i], (plus - minus) / (2 * step), 1e-7) << i;
  }
}

TEST(Psnr, KnownValueAndMask) {
  std::vector<float> a(3 * 4 * 4, 0.5f), b(3 * 4 * 4, 0.5f);
  for (int c = 0; c < 3; ++c) b[c * 16 + 5] = 0.6f;  // one pixel off by 0.1
  EXPECT_NEAR(Psnr(a.data(), b.data(), 4, 4, 3), -10 * std::log10(0.01 / 16), 1e-4);
  std::vector<unsigned char> mask(16, 1);
  mask[5] = 0;
  EXPECT_TRUE(std::isinf(Psnr(a.data(), b.data(), 4, 4, 3, mask.data())));
}

}  // namespace
}  // namespace mavis
