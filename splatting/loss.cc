#include "splatting/loss.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/parallel.h"

namespace mavis {
namespace {

constexpr int kRadius = 5;

template <typename T>
struct Window {
  T w[2 * kRadius + 1];
  Window() {
    T sum = 0;
    for (int i = -kRadius; i <= kRadius; ++i) sum += w[i + kRadius] = T(std::exp(-(i * i) / (2.0 * 1.5 * 1.5)));
    for (T& v : w) v /= sum;
  }
};

// Separable 11-tap Gaussian of each plane, zero outside the image. The kernel is symmetric, so
// the same filter is its own adjoint (used by the gradient).
template <typename T>
void Blur(const T* in, T* out, T* tmp, int width, int height, int planes) {
  static const Window<T> win;
  const std::size_t hw = static_cast<std::size_t>(width) * height;
  ParallelFor(static_cast<std::size_t>(planes) * height, [&](std::size_t begin, std::size_t end) {
    for (std::size_t row = begin; row < end; ++row) {
      const T* src = in + row * width;
      T* dst = tmp + row * width;
      // Borders tap by tap with the zero padding; the interior tap-outer so the x loop vectorises.
      const auto border = [&](int x) {
        T s = 0;
        const int lo = std::max(-kRadius, -x), hi = std::min(kRadius, width - 1 - x);
        for (int k = lo; k <= hi; ++k) s += win.w[k + kRadius] * src[x + k];
        dst[x] = s;
      };
      const int inner_lo = std::min(kRadius, width), inner_hi = std::max(inner_lo, width - kRadius);
      for (int x = 0; x < inner_lo; ++x) border(x);
      for (int x = inner_hi; x < width; ++x) border(x);
      std::fill(dst + inner_lo, dst + inner_hi, T(0));
      for (int k = -kRadius; k <= kRadius; ++k) {
        const T wk = win.w[k + kRadius];
        for (int x = inner_lo; x < inner_hi; ++x) dst[x] += wk * src[x + k];
      }
    }
  }, 16);
  ParallelFor(static_cast<std::size_t>(planes) * height, [&](std::size_t begin, std::size_t end) {
    for (std::size_t row = begin; row < end; ++row) {
      const std::size_t plane = row / height;
      const int y = static_cast<int>(row % height);
      T* dst = out + plane * hw + static_cast<std::size_t>(y) * width;
      std::fill(dst, dst + width, T(0));
      const int lo = std::max(-kRadius, -y), hi = std::min(kRadius, height - 1 - y);
      for (int k = lo; k <= hi; ++k) {
        const T wk = win.w[k + kRadius];
        const T* src = tmp + plane * hw + static_cast<std::size_t>(y + k) * width;
        for (int x = 0; x < width; ++x) dst[x] += wk * src[x];
      }
    }
  }, 16);
}

}  // namespace

template <typename T>
T Ssim(const T* x, const T* y, int width, int height, int planes, SsimWorkspace<T>* ws, T* dssim_dx,
       const unsigned char* mask) {
  const std::size_t n = static_cast<std::size_t>(width) * height * planes;
  for (auto* v : {&ws->mu_x, &ws->mu_y, &ws->e_xx, &ws->e_yy, &ws->e_xy, &ws->tmp, &ws->product}) v->resize(n);
  Blur(x, ws->mu_x.data(), ws->tmp.data(), width, height, planes);
  Blur(y, ws->mu_y.data(), ws->tmp.data(), width, height, planes);
  for (std::size_t i = 0; i < n; ++i) ws->product[i] = x[i] * x[i];
  Blur(ws->product.data(), ws->e_xx.data(), ws->tmp.data(), width, height, planes);
  for (std::size_t i = 0; i < n; ++i) ws->product[i] = y[i] * y[i];
  Blur(ws->product.data(), ws->e_yy.data(), ws->tmp.data(), width, height, planes);
  for (std::size_t i = 0; i < n; ++i) ws->product[i] = x[i] * y[i];
  Blur(ws->product.data(), ws->e_xy.data(), ws->tmp.data(), width, height, planes);
  const T c1 = T(0.01 * 0.01), c2 = T(0.03 * 0.03);
  if (dssim_dx) ws->da.resize(n), ws->db.resize(n), ws->dc.resize(n);
  double total = 0;
  std::size_t counted = 0;
  const std::size_t hw = static_cast<std::size_t>(width) * height;
  // The SSIM map goes to `product` (free by now) in parallel; the sum stays serial, in order.
  T* map = ws->product.data();
  ParallelFor(n, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const T mx = ws->mu_x[i], my = ws->mu_y[i];
      const T sx = ws->e_xx[i] - mx * mx, sy = ws->e_yy[i] - my * my, sxy = ws->e_xy[i] - mx * my;
      const T n1 = T(2) * mx * my + c1, n2 = T(2) * sxy + c2;
      const T d1 = mx * mx + my * my + c1, d2 = sx + sy + c2;
      const T s = n1 * n2 / (d1 * d2);
      map[i] = s;
      if (dssim_dx) {
        // Partials with respect to mu_x, E[x²] and E[xy] (sx, sxy depend on mu_x too).
        ws->da[i] = (T(2) * my * n2 - T(2) * my * n1) / (d1 * d2) - s * (T(2) * mx / d1 - T(2) * mx / d2);
        ws->db[i] = -s / d2;
        ws->dc[i] = T(2) * n1 / (d1 * d2);
      }
    }
  }, 1 << 14);
  for (std::size_t i = 0; i < n; ++i) {
    if (!mask || mask[i % hw]) total += map[i], ++counted;
  }
  if (dssim_dx) {
    const T inv = T(1) / T(n);
    Blur(ws->da.data(), ws->mu_x.data(), ws->tmp.data(), width, height, planes);
    Blur(ws->db.data(), ws->e_xx.data(), ws->tmp.data(), width, height, planes);
    Blur(ws->dc.data(), ws->e_xy.data(), ws->tmp.data(), width, height, planes);
    for (std::size_t i = 0; i < n; ++i) {
      dssim_dx[i] = (ws->mu_x[i] + T(2) * x[i] * ws->e_xx[i] + y[i] * ws->e_xy[i]) * inv;
    }
  }
  return counted > 0 ? T(total / double(counted)) : std::numeric_limits<T>::quiet_NaN();
}

template <typename T>
T PhotometricLoss(const T* rendered, const T* target, int width, int height, T lambda_dssim, SsimWorkspace<T>* ws,
                  T* dl_drendered) {
  const std::size_t n = static_cast<std::size_t>(width) * height * 3;
  const T ssim = Ssim(rendered, target, width, height, 3, ws, dl_drendered);
  double l1 = 0;
  const T w1 = (T(1) - lambda_dssim) / T(n);
  for (std::size_t i = 0; i < n; ++i) {
    const T d = rendered[i] - target[i];
    l1 += std::abs(d);
    const T sign = d > T(0) ? T(1) : (d < T(0) ? T(-1) : T(0));
    dl_drendered[i] = w1 * sign - lambda_dssim * dl_drendered[i];
  }
  return (T(1) - lambda_dssim) * T(l1 / double(n)) + lambda_dssim * (T(1) - ssim);
}

double Psnr(const float* a, const float* b, int width, int height, int planes, const unsigned char* mask) {
  const std::size_t hw = static_cast<std::size_t>(width) * height;
  double se = 0;
  std::size_t count = 0;
  for (int c = 0; c < planes; ++c) {
    for (std::size_t i = 0; i < hw; ++i) {
      if (mask && !mask[i]) continue;
      const double d = double(a[c * hw + i]) - double(b[c * hw + i]);
      se += d * d;
      ++count;
    }
  }
  if (count == 0) return std::numeric_limits<double>::quiet_NaN();
  const double mse = se / double(count);
  return mse > 0 ? -10.0 * std::log10(mse) : std::numeric_limits<double>::infinity();
}

template float Ssim(const float*, const float*, int, int, int, SsimWorkspace<float>*, float*, const unsigned char*);
template double Ssim(const double*, const double*, int, int, int, SsimWorkspace<double>*, double*, const unsigned char*);
template float PhotometricLoss(const float*, const float*, int, int, float, SsimWorkspace<float>*, float*);
template double PhotometricLoss(const double*, const double*, int, int, double, SsimWorkspace<double>*, double*);

}  // namespace mavis
