// Real spherical harmonics up to degree 3: view-dependent colour and its derivatives.
#pragma once

#include <algorithm>

#include "splatting/gaussians.h"

namespace mavis::sh {

inline constexpr double kC0 = 0.28209479177387814;
inline constexpr double kC1 = 0.4886025119029199;
inline constexpr double kC2[5] = {1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792,
                                  0.5462742152960396};
inline constexpr double kC3[7] = {-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
                                  -0.4570457994644658, 1.445305721320277, -0.5900435899266435};

inline int NumCoeffs(int degree) { return (degree + 1) * (degree + 1); }

// Basis values b[0..15] for unit direction (x, y, z) and, when d is set, db/dx, db/dy, db/dz.
template <typename T>
void Basis(int degree, T x, T y, T z, T* b, T (*d)[16] = nullptr) {
  b[0] = T(kC0);
  if (d) for (int a = 0; a < 3; ++a) std::fill(d[a], d[a] + 16, T(0));
  if (degree < 1) return;
  const T c1 = T(kC1);
  b[1] = -c1 * y;
  b[2] = c1 * z;
  b[3] = -c1 * x;
  if (d) {
    d[1][1] = -c1;
    d[2][2] = c1;
    d[0][3] = -c1;
  }
  if (degree < 2) return;
  const T xx = x * x, yy = y * y, zz = z * z;
  b[4] = T(kC2[0]) * x * y;
  b[5] = T(kC2[1]) * y * z;
  b[6] = T(kC2[2]) * (T(2) * zz - xx - yy);
  b[7] = T(kC2[3]) * x * z;
  b[8] = T(kC2[4]) * (xx - yy);
  if (d) {
    d[0][4] = T(kC2[0]) * y, d[1][4] = T(kC2[0]) * x;
    d[1][5] = T(kC2[1]) * z, d[2][5] = T(kC2[1]) * y;
    d[0][6] = T(-2 * kC2[2]) * x, d[1][6] = T(-2 * kC2[2]) * y, d[2][6] = T(4 * kC2[2]) * z;
    d[0][7] = T(kC2[3]) * z, d[2][7] = T(kC2[3]) * x;
    d[0][8] = T(2 * kC2[4]) * x, d[1][8] = T(-2 * kC2[4]) * y;
  }
  if (degree < 3) return;
  b[9] = T(kC3[0]) * y * (T(3) * xx - yy);
  b[10] = T(kC3[1]) * x * y * z;
  b[11] = T(kC3[2]) * y * (T(4) * zz - xx - yy);
  b[12] = T(kC3[3]) * z * (T(2) * zz - T(3) * xx - T(3) * yy);
  b[13] = T(kC3[4]) * x * (T(4) * zz - xx - yy);
  b[14] = T(kC3[5]) * z * (xx - yy);
  b[15] = T(kC3[6]) * x * (xx - T(3) * yy);
  if (d) {
    d[0][9] = T(kC3[0]) * T(6) * x * y, d[1][9] = T(kC3[0]) * T(3) * (xx - yy);
    d[0][10] = T(kC3[1]) * y * z, d[1][10] = T(kC3[1]) * x * z, d[2][10] = T(kC3[1]) * x * y;
    d[0][11] = T(kC3[2]) * T(-2) * x * y, d[1][11] = T(kC3[2]) * (T(4) * zz - xx - T(3) * yy),
    d[2][11] = T(kC3[2]) * T(8) * y * z;
    d[0][12] = T(kC3[3]) * T(-6) * x * z, d[1][12] = T(kC3[3]) * T(-6) * y * z,
    d[2][12] = T(kC3[3]) * (T(6) * zz - T(3) * xx - T(3) * yy);
    d[0][13] = T(kC3[4]) * (T(4) * zz - T(3) * xx - yy), d[1][13] = T(kC3[4]) * T(-2) * x * y,
    d[2][13] = T(kC3[4]) * T(8) * x * z;
    d[0][14] = T(kC3[5]) * T(2) * x * z, d[1][14] = T(kC3[5]) * T(-2) * y * z, d[2][14] = T(kC3[5]) * (xx - yy);
    d[0][15] = T(kC3[6]) * T(3) * (xx - yy), d[1][15] = T(kC3[6]) * T(-6) * x * y;
  }
}

// RGB = max(0, sum_k b_k * coeff_k + 0.5) as the reference; clamped[c] records the max.
template <typename T>
void Evaluate(int degree, const T* dir, const T* dc, const T* rest, T* rgb, bool* clamped) {
  T b[16];
  Basis(degree, dir[0], dir[1], dir[2], b);
  const int n = NumCoeffs(degree);
  for (int c = 0; c < 3; ++c) {
    T v = b[0] * dc[c];
    for (int k = 1; k < n; ++k) v += b[k] * rest[c * kShRest + k - 1];
    v += T(0.5);
    clamped[c] = v < T(0);
    rgb[c] = clamped[c] ? T(0) : v;
  }
}

// Adds dL/dcoefficients and returns dL/ddir (unit direction) for dL/drgb; g_rest may be null
// (higher-order coefficients frozen this iteration).
template <typename T>
void Backward(int degree, const T* dir, const T* rest, const T* dl_drgb, const bool* clamped, T* g_dc,
              T* g_rest, T* dl_ddir) {
  T b[16], d[3][16];
  Basis(degree, dir[0], dir[1], dir[2], b, d);
  const int n = NumCoeffs(degree);
  dl_ddir[0] = dl_ddir[1] = dl_ddir[2] = T(0);
  for (int c = 0; c < 3; ++c) {
    if (clamped[c]) continue;
    const T g = dl_drgb[c];
    g_dc[c] += b[0] * g;
    for (int k = 1; k < n; ++k) {
      const T coeff = rest[c * kShRest + k - 1];
      if (g_rest) g_rest[c * kShRest + k - 1] += b[k] * g;
      for (int a = 0; a < 3; ++a) dl_ddir[a] += d[a][k] * coeff * g;
    }
  }
}

}  // namespace mavis::sh
