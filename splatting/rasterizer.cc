// Hand-written: no CPU 3DGS rasteriser library exists; the math follows Kerbl et al. 2023.
#include "splatting/rasterizer.h"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <bit>
#include <cmath>
#include <numeric>

#include "core/parallel.h"
#include "splatting/sh.h"

namespace mavis {
namespace {

// exp(x) for x <= 0 in float: 2^round(t) * 2^f with a degree-6 series on |f| <= 0.5 (relative
// error ~2e-7); branch-free so the pixel loops vectorise. Doubles use std::exp (reference path).
inline float ExpNonPositive(float x) {
  const float t = std::max(x, -87.0f) * 1.4426950408889634f;
  // Round to nearest by the 1.5 * 2^23 trick (|t| < 2^22): std::nearbyint does not vectorise.
  const float r = (t + 12582912.0f) - 12582912.0f;
  const float f = (t - r) * 0.6931471805599453f;
  float p = 1.0f / 720.0f;
  p = p * f + 1.0f / 120.0f;
  p = p * f + 1.0f / 24.0f;
  p = p * f + 1.0f / 6.0f;
  p = p * f + 0.5f;
  p = p * f + 1.0f;
  p = p * f + 1.0f;
  const std::int32_t bits = (static_cast<std::int32_t>(r) + 127) << 23;
  return p * std::bit_cast<float>(bits);
}
inline double ExpNonPositive(double x) { return std::exp(x); }

template <typename T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <typename T>
using Mat3 = Eigen::Matrix<T, 3, 3>;

template <typename T>
Mat3<T> RotationOf(const T* q, T* norm) {
  const T n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  *norm = n;
  const T w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
  Mat3<T> r;
  r << T(1) - T(2) * (y * y + z * z), T(2) * (x * y - w * z), T(2) * (x * z + w * y),  //
      T(2) * (x * y + w * z), T(1) - T(2) * (x * x + z * z), T(2) * (y * z - w * x),   //
      T(2) * (x * z - w * y), T(2) * (y * z + w * x), T(1) - T(2) * (x * x + y * y);
  return r;
}

template <typename T>
struct CameraT {
  Mat3<T> rot;  // cam_from_world rotation
  Vec3<T> trans;
  Vec3<T> center;  // camera centre in world
  T fx, fy, cx, cy, lim_x, lim_y, near;
  explicit CameraT(const RasterCamera& c) {
    rot = c.cam_from_world.rotation.toRotationMatrix().cast<T>();
    trans = c.cam_from_world.translation.cast<T>();
    center = (-(c.cam_from_world.rotation.conjugate() * c.cam_from_world.translation)).cast<T>();
    fx = T(c.fx), fy = T(c.fy), cx = T(c.cx), cy = T(c.cy), near = T(c.near);
    // The reference clamps x/z to 1.3 tan(fov/2) before the Jacobian so Gaussians far outside the
    // view do not blow up; here per side, since cx need not be centred.
    lim_x = T(1.3 * std::max(c.cx + 0.5, c.width - 0.5 - c.cx) / c.fx);
    lim_y = T(1.3 * std::max(c.cy + 0.5, c.height - 0.5 - c.cy) / c.fy);
  }
};

template <typename T>
void Preprocess(const GaussiansT<T>& m, const CameraT<T>& cam, int degree, int width, int height, RasterState<T>* s) {
  const std::size_t n = m.size();
  ParallelFor(
      n,
      [&](std::size_t begin, std::size_t end) {
        for (std::size_t i = begin; i < end; ++i) {
          s->radius[i] = 0;
          const Vec3<T> p(m.means[3 * i], m.means[3 * i + 1], m.means[3 * i + 2]);
          const Vec3<T> t = cam.rot * p + cam.trans;
          s->cam_points[3 * i] = t.x(), s->cam_points[3 * i + 1] = t.y(), s->cam_points[3 * i + 2] = t.z();
          s->depth[i] = t.z();
          if (!(t.z() > cam.near)) continue;
          T qn;
          const Mat3<T> r = RotationOf(&m.rotations[4 * i], &qn);
          const Vec3<T> sc(std::exp(m.log_scales[3 * i]), std::exp(m.log_scales[3 * i + 1]),
                           std::exp(m.log_scales[3 * i + 2]));
          const Mat3<T> mm = r * sc.asDiagonal();
          const Mat3<T> sigma = mm * mm.transpose();
          const T iz = T(1) / t.z();
          const T ux = std::clamp(t.x() * iz, -cam.lim_x, cam.lim_x),
                  uy = std::clamp(t.y() * iz, -cam.lim_y, cam.lim_y);
          Eigen::Matrix<T, 2, 3> j;
          j << cam.fx * iz, T(0), -cam.fx * ux * iz, T(0), cam.fy * iz, -cam.fy * uy * iz;
          const Eigen::Matrix<T, 2, 3> tm = j * cam.rot;
          const Eigen::Matrix<T, 2, 2> cov = tm * sigma * tm.transpose();
          const T a = cov(0, 0) + T(0.3), b = cov(0, 1), c = cov(1, 1) + T(0.3);
          const T det = a * c - b * b;
          if (!(det > T(0))) continue;
          const T mid = T(0.5) * (a + c);
          const T lambda = mid + std::sqrt(std::max(T(0.1), mid * mid - det));
          const T u = cam.fx * t.x() * iz + cam.cx, v = cam.fy * t.y() * iz + cam.cy;
          // 3 sigma as the reference, or less where even the centre's alpha o * exp(power) falls
          // below 1/255: pixels beyond that ellipse are skipped by the blending test anyway.
          const T opacity = T(1) / (T(1) + std::exp(-m.opacities[i]));
          if (!(T(255) * opacity > T(1))) continue;
          const T sigmas = std::min(T(3), std::sqrt(T(2) * std::log(T(255) * opacity)));
          const T rad = std::ceil(sigmas * std::sqrt(lambda));
          // The ellipse at `sigmas` lies inside the box of half-sides sigmas * sqrt(cov_xx), sigmas
          // * sqrt(cov_yy): tighter than the circle of radius `rad` for elongated Gaussians.
          const T ex = std::min(rad, std::ceil(sigmas * std::sqrt(a))), ey = std::min(rad, std::ceil(sigmas * std::sqrt(c)));
          if (!std::isfinite(u) || !std::isfinite(v) || !std::isfinite(rad)) continue;
          const auto tile_lo = [](T x, int tiles) {
            return std::clamp(static_cast<int>(std::floor(x / T(kTileSize))), 0, tiles);
          };
          const int x0 = tile_lo(u - ex, s->tiles_x), x1 = tile_lo(u + ex + T(kTileSize - 1), s->tiles_x);
          const int y0 = tile_lo(v - ey, s->tiles_y), y1 = tile_lo(v + ey + T(kTileSize - 1), s->tiles_y);
          if (x0 >= x1 || y0 >= y1) continue;
          (void)width, (void)height;
          s->radius[i] = static_cast<int>(rad);
          s->extent[2 * i] = ex, s->extent[2 * i + 1] = ey;
          s->rect[4 * i] = x0, s->rect[4 * i + 1] = x1, s->rect[4 * i + 2] = y0, s->rect[4 * i + 3] = y1;
          s->mean2d[2 * i] = u, s->mean2d[2 * i + 1] = v;
          s->conic[3 * i] = c / det, s->conic[3 * i + 1] = -b / det, s->conic[3 * i + 2] = a / det;
          s->opacity[i] = opacity;
          Vec3<T> dir = p - cam.center;
          dir /= dir.norm();
          bool cl[3];
          sh::Evaluate(degree, dir.data(), &m.sh_dc[3 * i], &m.sh_rest[45 * i], &s->rgb[3 * i], cl);
          for (int k = 0; k < 3; ++k) s->clamped[3 * i + k] = cl[k];
        }
      },
      1024);
}

template <typename T>
void Bin(std::size_t n, RasterState<T>* s) {
  // Pairs are numbered per Gaussian (index order); lists per tile hold them in depth order.
  s->pair_offset.resize(n + 1);
  s->pair_offset[0] = 0;
  s->order.clear();
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t count = 0;
    if (s->radius[i] > 0) {
      const std::int32_t* r = &s->rect[4 * i];
      count = static_cast<std::uint32_t>((r[1] - r[0]) * (r[3] - r[2]));
      s->order.push_back(static_cast<std::uint32_t>(i));
    }
    s->pair_offset[i + 1] = s->pair_offset[i] + count;
  }
  std::sort(s->order.begin(), s->order.end(), [s](std::uint32_t a, std::uint32_t b) {
    return s->depth[a] < s->depth[b] || (s->depth[a] == s->depth[b] && a < b);
  });
  const int tiles = s->tiles_x * s->tiles_y;
  s->tile_start.assign(tiles + 1, 0);
  for (std::uint32_t g : s->order) {
    const std::int32_t* r = &s->rect[4 * g];
    for (int ty = r[2]; ty < r[3]; ++ty)
      for (int tx = r[0]; tx < r[1]; ++tx) ++s->tile_start[ty * s->tiles_x + tx + 1];
  }
  for (int t = 0; t < tiles; ++t) s->tile_start[t + 1] += s->tile_start[t];
  const std::size_t pairs = s->pair_offset[n];
  s->tile_gauss.resize(pairs);
  s->tile_pair.resize(pairs);
  s->tile_cursor.assign(s->tile_start.begin(), s->tile_start.end() - 1);
  for (std::uint32_t g : s->order) {
    const std::int32_t* r = &s->rect[4 * g];
    std::uint32_t k = s->pair_offset[g];
    for (int ty = r[2]; ty < r[3]; ++ty)
      for (int tx = r[0]; tx < r[1]; ++tx) {
        const std::uint32_t at = s->tile_cursor[ty * s->tiles_x + tx]++;
        s->tile_gauss[at] = g;
        s->tile_pair[at] = k++;
      }
  }
}

template <typename T>
void TilePixels(const RasterState<T>& s, int tile, T* px, T* py, T* inside) {
  const int x0 = (tile % s.tiles_x) * kTileSize, y0 = (tile / s.tiles_x) * kTileSize;
  for (int p = 0; p < kTilePixels; ++p) {
    const int x = x0 + p % kTileSize, y = y0 + p / kTileSize;
    px[p] = T(x), py[p] = T(y);
    inside[p] = (x < s.width && y < s.height) ? T(1) : T(0);
  }
}

// A tile is 16 rows of two 8-pixel chunks; a chunk is one AVX2 vector of floats. Each kernel below
// runs over the chunks that Gaussian g's box touches (most Gaussians cover a few rows and one
// chunk of most tiles they are listed in), and inside a chunk over its 8 lanes with a fixed trip
// count the compiler turns into straight-line vector code.
inline constexpr int kChunk = 8;
inline constexpr int kChunksPerRow = kTileSize / kChunk;

struct ChunkRange {
  int row_lo, row_hi, col_lo, col_hi;  // rows [row_lo, row_hi), chunks [col_lo, col_hi) of a row
};

template <typename T>
[[gnu::always_inline]] inline bool Chunks(const RasterState<T>& s, std::uint32_t g, int x0, int y0, ChunkRange* c) {
  const T mx = s.mean2d[2 * g], my = s.mean2d[2 * g + 1], ex = s.extent[2 * g], ey = s.extent[2 * g + 1];
  c->row_lo = std::max(0, static_cast<int>(std::floor(my - ey)) - y0);
  c->row_hi = std::min(kTileSize, static_cast<int>(std::floor(my + ey)) - y0 + 1);
  c->col_lo = std::max(0, static_cast<int>(std::floor(mx - ex)) - x0) / kChunk;
  c->col_hi = (std::min(kTileSize - 1, static_cast<int>(std::floor(mx + ex)) - x0) + kChunk) / kChunk;
  return c->row_lo < c->row_hi && c->col_lo < c->col_hi;
}

template <typename T>
void ForwardTile(int tile, RasterState<T>* s, T* image) {
  // alive: 1 while the pixel is inside the image and not saturated. All state is arithmetic
  // (no bools stored), so the chunk loop has no control flow.
  alignas(64) T px[kTilePixels], py[kTilePixels], alive[kTilePixels], tr[kTilePixels];
  alignas(64) T cr[kTilePixels], cg[kTilePixels], cb[kTilePixels], last[kTilePixels];
  TilePixels(*s, tile, px, py, alive);
  for (int p = 0; p < kTilePixels; ++p) tr[p] = T(1), cr[p] = cg[p] = cb[p] = T(0), last[p] = T(0);
  const int x0 = (tile % s->tiles_x) * kTileSize, y0 = (tile / s->tiles_x) * kTileSize;
  const std::uint32_t begin = s->tile_start[tile], end = s->tile_start[tile + 1];
  const T min_alpha = T(1.0 / 255.0);
  for (std::uint32_t k = begin; k < end; ++k) {
    const std::uint32_t g = s->tile_gauss[k];
    ChunkRange range;
    if (Chunks(*s, g, x0, y0, &range)) {
      const T mx = s->mean2d[2 * g], my = s->mean2d[2 * g + 1];
      const T ca = s->conic[3 * g], cbb = s->conic[3 * g + 1], cc = s->conic[3 * g + 2];
      const T op = s->opacity[g], r = s->rgb[3 * g], gg = s->rgb[3 * g + 1], b = s->rgb[3 * g + 2];
      const T kk = T(k - begin + 1);  // list position + 1, exact in float below 2^24
      for (int row = range.row_lo; row < range.row_hi; ++row) {
        for (int chunk = range.col_lo; chunk < range.col_hi; ++chunk) {
          const int p0 = row * kTileSize + chunk * kChunk;
#pragma omp simd
          for (int q = p0; q < p0 + kChunk; ++q) {
            const T dx = mx - px[q], dy = my - py[q];
            const T power = T(-0.5) * (ca * dx * dx + cc * dy * dy) - cbb * dx * dy;
            const T raw = std::min(T(0.99), op * ExpNonPositive(std::min(power, T(0))));
            // Chained selects, not `a & b` of bools: GCC 12 cannot vectorise the bool-to-int
            // conversion that combining comparisons creates.
            T alpha = raw >= min_alpha ? raw : T(0);
            alpha = power <= T(0) ? alpha : T(0);
            alpha *= alive[q];
            const T test = tr[q] * (T(1) - alpha);
            const T go = test < T(1e-4) ? T(0) : T(1);  // this one would saturate: stop before it
            alpha *= go;
            alive[q] *= go;
            const T w = alpha * tr[q];
            cr[q] += w * r, cg[q] += w * gg, cb[q] += w * b;
            tr[q] *= T(1) - alpha;
            last[q] = alpha > T(0) ? kk : last[q];
          }
        }
      }
    }
    if (((k - begin) & 31) == 31) {
      T any = 0;
      for (int p = 0; p < kTilePixels; ++p) any += alive[p];
      if (any == T(0)) break;
    }
  }
  const std::size_t hw = static_cast<std::size_t>(s->width) * s->height;
  for (int p = 0; p < kTilePixels; ++p) {
    const int x = x0 + p % kTileSize, y = y0 + p / kTileSize;
    if (x >= s->width || y >= s->height) continue;
    const std::size_t at = static_cast<std::size_t>(y) * s->width + x;
    image[at] = cr[p] + tr[p] * s->bg[0];
    image[hw + at] = cg[p] + tr[p] * s->bg[1];
    image[2 * hw + at] = cb[p] + tr[p] * s->bg[2];
    s->final_t[at] = tr[p];
    s->n_contrib[at] = static_cast<typename RasterState<T>::Index>(last[p]);
  }
}

template <typename T>
void BackwardTile(int tile, const T* dl_dimage, RasterState<T>* s) {
  alignas(64) T px[kTilePixels], py[kTilePixels], inside[kTilePixels], tr[kTilePixels];
  alignas(64) T ar[kTilePixels], ag[kTilePixels], ab[kTilePixels], la[kTilePixels];
  alignas(64) T lr[kTilePixels], lg[kTilePixels], lb[kTilePixels];
  alignas(64) T dr[kTilePixels], dg[kTilePixels], db[kTilePixels], bgdot[kTilePixels], last[kTilePixels];
  TilePixels(*s, tile, px, py, inside);
  const int x0 = (tile % s->tiles_x) * kTileSize, y0 = (tile / s->tiles_x) * kTileSize;
  const std::size_t hw = static_cast<std::size_t>(s->width) * s->height;
  std::uint32_t max_last = 0;
  for (int p = 0; p < kTilePixels; ++p) {
    ar[p] = ag[p] = ab[p] = la[p] = lr[p] = lg[p] = lb[p] = T(0);
    const int x = x0 + p % kTileSize, y = y0 + p / kTileSize;
    if (inside[p] == T(0)) {
      tr[p] = T(1), dr[p] = dg[p] = db[p] = bgdot[p] = T(0), last[p] = T(0);
      continue;
    }
    const std::size_t at = static_cast<std::size_t>(y) * s->width + x;
    tr[p] = s->final_t[at];
    last[p] = T(s->n_contrib[at]);
    dr[p] = dl_dimage[at], dg[p] = dl_dimage[hw + at], db[p] = dl_dimage[2 * hw + at];
    bgdot[p] = tr[p] * (s->bg[0] * dr[p] + s->bg[1] * dg[p] + s->bg[2] * db[p]);
    max_last = std::max(max_last, static_cast<std::uint32_t>(s->n_contrib[at]));
  }
  const std::uint32_t begin = s->tile_start[tile], end = s->tile_start[tile + 1];
  for (std::uint32_t k = begin + max_last; k < end; ++k) {
    std::fill_n(&s->pair_grads[9 * std::size_t(s->tile_pair[k])], 9, T(0));
  }
  const T min_alpha = T(1.0 / 255.0);
  for (std::uint32_t j = max_last; j-- > 0;) {
    const std::uint32_t k = begin + j;
    const std::uint32_t g = s->tile_gauss[k];
    // Per-lane partial sums over the chunks, reduced once per (tile, Gaussian).
    alignas(64) T acc[9][kChunk] = {};
    ChunkRange range;
    if (Chunks(*s, g, x0, y0, &range)) {
      const T mx = s->mean2d[2 * g], my = s->mean2d[2 * g + 1];
      const T ca = s->conic[3 * g], cbb = s->conic[3 * g + 1], cc = s->conic[3 * g + 2];
      const T op = s->opacity[g], r = s->rgb[3 * g], gg = s->rgb[3 * g + 1], b = s->rgb[3 * g + 2];
      const T jf = T(j);
      for (int row = range.row_lo; row < range.row_hi; ++row) {
        for (int chunk = range.col_lo; chunk < range.col_hi; ++chunk) {
          const int p0 = row * kTileSize + chunk * kChunk;
#pragma omp simd
          for (int l = 0; l < kChunk; ++l) {
            const int q = p0 + l;
            const T dx = mx - px[q], dy = my - py[q];
            const T power = T(-0.5) * (ca * dx * dx + cc * dy * dy) - cbb * dx * dy;
            const T gauss = ExpNonPositive(std::min(power, T(0)));
            const T raw = op * gauss;
            const T alpha = std::min(T(0.99), raw);
            T used = alpha >= min_alpha ? alpha : T(0);  // chained selects as in ForwardTile
            used = power <= T(0) ? used : T(0);
            used = jf < last[q] ? used : T(0);
            const bool use = used > T(0);
            const T one_minus = T(1) - alpha;
            const T tprev = tr[q] / one_minus;
            const T w = use ? alpha * tprev : T(0);
            acc[6][l] += w * dr[q], acc[7][l] += w * dg[q], acc[8][l] += w * db[q];
            const T nar = la[q] * lr[q] + (T(1) - la[q]) * ar[q];
            const T nag = la[q] * lg[q] + (T(1) - la[q]) * ag[q];
            const T nab = la[q] * lb[q] + (T(1) - la[q]) * ab[q];
            const T dl_dalpha = ((r - nar) * dr[q] + (gg - nag) * dg[q] + (b - nab) * db[q]) * tprev - bgdot[q] / one_minus;
            T dl_dgauss = use ? dl_dalpha : T(0);
            dl_dgauss = raw < T(0.99) ? dl_dgauss : T(0);  // the clamp at 0.99 has zero slope
            acc[5][l] += gauss * dl_dgauss;
            const T dl_dpower = op * gauss * dl_dgauss;
            acc[0][l] += dl_dpower * (-ca * dx - cbb * dy);
            acc[1][l] += dl_dpower * (-cc * dy - cbb * dx);
            acc[2][l] += dl_dpower * (T(-0.5) * dx * dx);
            acc[3][l] += dl_dpower * (-dx * dy);
            acc[4][l] += dl_dpower * (T(-0.5) * dy * dy);
            tr[q] = use ? tprev : tr[q];
            ar[q] = use ? nar : ar[q], ag[q] = use ? nag : ag[q], ab[q] = use ? nab : ab[q];
            la[q] = use ? alpha : la[q];
            lr[q] = use ? r : lr[q], lg[q] = use ? gg : lg[q], lb[q] = use ? b : lb[q];
          }
        }
      }
    }
    T* out = &s->pair_grads[9 * std::size_t(s->tile_pair[k])];
    for (int c = 0; c < 9; ++c) {
      T sum = 0;
      for (int l = 0; l < kChunk; ++l) sum += acc[c][l];
      out[c] = sum;
    }
  }
}

// Chains the screen-space partials of Gaussian i back to its parameters; with `pose`, writes its
// term of the camera pose gradient (6 values, see RasterizeBackward).
template <typename T>
void BackwardGaussian(std::size_t i, const GaussiansT<T>& m, const CameraT<T>& cam, const RasterState<T>& s,
                      const T* gs, GaussiansT<T>* grads, T* pose) {
  const Vec3<T> p(m.means[3 * i], m.means[3 * i + 1], m.means[3 * i + 2]);
  const Vec3<T> t(s.cam_points[3 * i], s.cam_points[3 * i + 1], s.cam_points[3 * i + 2]);
  // Colour (SH) and its view direction.
  Vec3<T> dirv = p - cam.center;
  const T dist = dirv.norm();
  const Vec3<T> dir = dirv / dist;
  bool cl[3] = {s.clamped[3 * i] != 0, s.clamped[3 * i + 1] != 0, s.clamped[3 * i + 2] != 0};
  Vec3<T> dl_ddir;
  sh::Backward(s.sh_degree, dir.data(), &m.sh_rest[45 * i], gs + 6, cl, &grads->sh_dc[3 * i],
               grads->sh_rest.empty() ? nullptr : &grads->sh_rest[45 * i], dl_ddir.data());
  const Vec3<T> dl_dp_sh = (dl_ddir - dir * dir.dot(dl_ddir)) / dist;
  // Opacity.
  const T o = s.opacity[i];
  grads->opacities[i] += gs[5] * o * (T(1) - o);
  // Conic -> 2D covariance: d(Q^-1) = -Q dQ Q.
  const T qa = s.conic[3 * i], qb = s.conic[3 * i + 1], qc = s.conic[3 * i + 2];
  Eigen::Matrix<T, 2, 2> q, gq;
  q << qa, qb, qb, qc;
  gq << gs[2], T(0.5) * gs[3], T(0.5) * gs[3], gs[4];
  const Eigen::Matrix<T, 2, 2> d_cov = -q * gq * q;
  // 2D covariance -> Sigma and the Jacobian.
  T qn;
  const Mat3<T> r = RotationOf(&m.rotations[4 * i], &qn);
  const Vec3<T> sc(std::exp(m.log_scales[3 * i]), std::exp(m.log_scales[3 * i + 1]), std::exp(m.log_scales[3 * i + 2]));
  const Mat3<T> mm = r * sc.asDiagonal();
  const Mat3<T> sigma = mm * mm.transpose();
  const T iz = T(1) / t.z();
  const T rx = t.x() * iz, ry = t.y() * iz;
  const bool clamp_x = rx < -cam.lim_x || rx > cam.lim_x, clamp_y = ry < -cam.lim_y || ry > cam.lim_y;
  const T ux = std::clamp(rx, -cam.lim_x, cam.lim_x), uy = std::clamp(ry, -cam.lim_y, cam.lim_y);
  Eigen::Matrix<T, 2, 3> j;
  j << cam.fx * iz, T(0), -cam.fx * ux * iz, T(0), cam.fy * iz, -cam.fy * uy * iz;
  const Eigen::Matrix<T, 2, 3> tm = j * cam.rot;
  const Mat3<T> d_sigma = tm.transpose() * d_cov * tm;
  const Eigen::Matrix<T, 2, 3> d_tm = T(2) * d_cov * tm * sigma;
  const Eigen::Matrix<T, 2, 3> d_j = d_tm * cam.rot.transpose();
  // J(t): J00 = fx/z, J02 = -fx ux/z with ux = x/z unless clamped (then constant); same for y.
  Vec3<T> dl_dt = Vec3<T>::Zero();
  const T iz2 = iz * iz;
  dl_dt.z() += d_j(0, 0) * (-cam.fx * iz2) + d_j(1, 1) * (-cam.fy * iz2);
  if (clamp_x) {
    dl_dt.z() += d_j(0, 2) * (cam.fx * ux * iz2);
  } else {
    dl_dt.x() += d_j(0, 2) * (-cam.fx * iz2);
    dl_dt.z() += d_j(0, 2) * (T(2) * cam.fx * t.x() * iz2 * iz);
  }
  if (clamp_y) {
    dl_dt.z() += d_j(1, 2) * (cam.fy * uy * iz2);
  } else {
    dl_dt.y() += d_j(1, 2) * (-cam.fy * iz2);
    dl_dt.z() += d_j(1, 2) * (T(2) * cam.fy * t.y() * iz2 * iz);
  }
  // Mean: u = fx x/z + cx, v = fy y/z + cy.
  dl_dt.x() += gs[0] * cam.fx * iz;
  dl_dt.y() += gs[1] * cam.fy * iz;
  dl_dt.z() += -gs[0] * cam.fx * t.x() * iz2 - gs[1] * cam.fy * t.y() * iz2;
  const Vec3<T> dl_dp = dl_dp_sh + cam.rot.transpose() * dl_dt;
  for (int k = 0; k < 3; ++k) grads->means[3 * i + k] += dl_dp[k];
  if (pose) {
    // Left perturbation Exp(rho, omega): t -> t + omega x t + rho, camera-frame covariance
    // Sc -> exp(omega^) Sc exp(-omega^), camera centre -> c - R^T rho (the SH view direction).
    // With G = dL/dSc: dL/domega = -2 vee(Sc G - G Sc), since tr([a]x [w]x) = -2 a.w.
    const Vec3<T> d_rho = dl_dt + cam.rot * dl_dp_sh;
    const Mat3<T> sc_cam = cam.rot * sigma * cam.rot.transpose();
    const Mat3<T> g_cam = cam.rot * d_sigma * cam.rot.transpose();
    const Mat3<T> a = sc_cam * g_cam - g_cam * sc_cam;
    const Vec3<T> d_omega = t.cross(dl_dt) - T(2) * Vec3<T>(a(2, 1), a(0, 2), a(1, 0));
    for (int k = 0; k < 3; ++k) pose[k] = d_rho[k], pose[3 + k] = d_omega[k];
  }
  // Sigma = M M^T with M = R S.
  const Mat3<T> d_m = T(2) * d_sigma * mm;
  for (int k = 0; k < 3; ++k) grads->log_scales[3 * i + k] += d_m.col(k).dot(r.col(k)) * sc[k];
  Mat3<T> d_r;
  for (int k = 0; k < 3; ++k) d_r.col(k) = d_m.col(k) * sc[k];
  const T* qr = &m.rotations[4 * i];
  const T w = qr[0] / qn, x = qr[1] / qn, y = qr[2] / qn, z = qr[3] / qn;
  auto dot = [&d_r](const Mat3<T>& a) { return (d_r.array() * a.array()).sum(); };
  Mat3<T> dw, dx, dy, dz;
  dw << T(0), -2 * z, 2 * y, 2 * z, T(0), -2 * x, -2 * y, 2 * x, T(0);
  dx << T(0), 2 * y, 2 * z, 2 * y, -4 * x, -2 * w, 2 * z, 2 * w, -4 * x;
  dy << -4 * y, 2 * x, 2 * w, 2 * x, T(0), 2 * z, -2 * w, 2 * z, -4 * y;
  dz << -4 * z, -2 * w, 2 * x, 2 * w, -4 * z, 2 * y, 2 * x, 2 * y, T(0);
  Eigen::Matrix<T, 4, 1> dqn(dot(dw), dot(dx), dot(dy), dot(dz));
  const Eigen::Matrix<T, 4, 1> qv(w, x, y, z);
  const Eigen::Matrix<T, 4, 1> dq = (dqn - qv * qv.dot(dqn)) / qn;
  for (int k = 0; k < 4; ++k) grads->rotations[4 * i + k] += dq[k];
}

}  // namespace

template <typename T>
void RasterizeForward(const GaussiansT<T>& model, const RasterCamera& camera, int sh_degree, const T bg[3],
                      RasterState<T>* s, T* image) {
  const std::size_t n = model.size();
  s->width = camera.width, s->height = camera.height, s->sh_degree = sh_degree;
  s->tiles_x = (camera.width + kTileSize - 1) / kTileSize;
  s->tiles_y = (camera.height + kTileSize - 1) / kTileSize;
  for (int c = 0; c < 3; ++c) s->bg[c] = bg[c];
  s->cam_points.resize(3 * n), s->mean2d.resize(2 * n), s->conic.resize(3 * n), s->rgb.resize(3 * n);
  s->opacity.resize(n), s->radius.resize(n), s->extent.resize(2 * n), s->rect.resize(4 * n), s->clamped.resize(3 * n), s->depth.resize(n);
  const std::size_t hw = static_cast<std::size_t>(camera.width) * camera.height;
  s->final_t.resize(hw), s->n_contrib.resize(hw);
  const CameraT<T> cam(camera);
  Preprocess(model, cam, sh_degree, camera.width, camera.height, s);
  Bin(n, s);
  ParallelFor(static_cast<std::size_t>(s->tiles_x) * s->tiles_y, [&](std::size_t begin, std::size_t end) {
    for (std::size_t t = begin; t < end; ++t) ForwardTile(static_cast<int>(t), s, image);
  });
}

template <typename T>
void RasterizeBackward(const GaussiansT<T>& model, const RasterCamera& camera, const T* dl_dimage, RasterState<T>* s,
                       GaussiansT<T>* grads, T dl_dpose[6]) {
  const std::size_t n = model.size();
  s->pair_grads.resize(9 * s->NumPairs());
  ParallelFor(static_cast<std::size_t>(s->tiles_x) * s->tiles_y, [&](std::size_t begin, std::size_t end) {
    for (std::size_t t = begin; t < end; ++t) BackwardTile(static_cast<int>(t), dl_dimage, s);
  });
  s->grad_mean2d.assign(2 * n, T(0));
  if (dl_dpose) s->pose_grads.assign(6 * n, T(0));
  const CameraT<T> cam(camera);
  ParallelFor(
      n,
      [&](std::size_t begin, std::size_t end) {
        for (std::size_t i = begin; i < end; ++i) {
          if (s->radius[i] <= 0) continue;
          T gs[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
          for (std::uint32_t k = s->pair_offset[i]; k < s->pair_offset[i + 1]; ++k) {
            for (int c = 0; c < 9; ++c) gs[c] += s->pair_grads[9 * std::size_t(k) + c];
          }
          s->grad_mean2d[2 * i] = gs[0], s->grad_mean2d[2 * i + 1] = gs[1];
          BackwardGaussian(i, model, cam, *s, gs, grads, dl_dpose ? &s->pose_grads[6 * i] : nullptr);
        }
      },
      1024);
  if (dl_dpose) {  // in index order, in double: independent of the thread schedule
    double sum[6] = {0, 0, 0, 0, 0, 0};
    for (std::size_t i = 0; i < n; ++i)
      for (int k = 0; k < 6; ++k) sum[k] += double(s->pose_grads[6 * i + k]);
    for (int k = 0; k < 6; ++k) dl_dpose[k] = T(sum[k]);
  }
}

Rigid3d PoseExp(const double xi[6]) {
  const Eigen::Vector3d omega(xi[3], xi[4], xi[5]);
  const double angle = omega.norm();
  const Eigen::Quaterniond q = angle > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, omega / angle)) : Eigen::Quaterniond::Identity();
  return Rigid3d(q, Eigen::Vector3d(xi[0], xi[1], xi[2]));
}

template void RasterizeForward(const GaussiansT<float>&, const RasterCamera&, int, const float[3], RasterState<float>*,
                               float*);
template void RasterizeForward(const GaussiansT<double>&, const RasterCamera&, int, const double[3],
                               RasterState<double>*, double*);
template void RasterizeBackward(const GaussiansT<float>&, const RasterCamera&, const float*, RasterState<float>*,
                                GaussiansT<float>*, float[6]);
template void RasterizeBackward(const GaussiansT<double>&, const RasterCamera&, const double*, RasterState<double>*,
                                GaussiansT<double>*, double[6]);

}  // namespace mavis
