// Hand-written: there is no packaged CSF. Follows Zhang et al. 2016 (Verlet cloth, vertical-only
// springs, collision with the highest inverted point per cell, slope post-processing).
#include "flight/perception/csf.h"

#include <algorithm>
#include <cmath>
#include <deque>

#include "core/error.h"
#include "core/parallel.h"

namespace mavis {

void CsfOptions::Check() const {
  auto positive = [](double v, const char* name) {
    MAVIS_CHECK_INPUT(v > 0.0 && std::isfinite(v), "csf.{} must be finite and > 0, got {}", name, v);
  };
  positive(cloth_resolution, "cloth_resolution");
  MAVIS_CHECK_INPUT(rigidness >= 1 && rigidness <= 3, "csf.rigidness must be in [1, 3], got {}", rigidness);
  MAVIS_CHECK_INPUT(time_step > 0.0 && time_step <= 2.0, "csf.time_step must be in (0, 2], got {}", time_step);
  positive(class_threshold, "class_threshold");
  MAVIS_CHECK_INPUT(iterations >= 1 && iterations <= 100000, "csf.iterations must be in [1, 100000], got {}",
                    iterations);
  positive(gravity, "gravity");
  MAVIS_CHECK_INPUT(damping >= 0.0 && damping < 1.0, "csf.damping must be in [0, 1), got {}", damping);
  positive(smoothing_height, "smoothing_height");
  MAVIS_CHECK_INPUT(min_level_area >= 0.0 && std::isfinite(min_level_area),
                    "csf.min_level_area must be finite and >= 0, got {}", min_level_area);
  positive(convergence, "convergence");
}

Cloth::Cloth(const CsfOptions& options, Eigen::Vector2d origin, int cols, int rows, double start_height)
    : height(static_cast<std::size_t>(cols) * rows, start_height),
      old_height(height),
      surface(height.size(), kNoSurface),
      movable(height.size(), 1),
      options_(options),
      origin_(origin),
      cols_(cols),
      rows_(rows) {}

void Cloth::SetSurface(const std::vector<double>& surface_h) {
  surface = surface_h;
  // Empty cells take the mean of the nearest filled cells left/right/up/down (scanline fill),
  // so holes in the cloud (occlusion) do not let the cloth fall through.
  std::vector<double> filled = surface;
  for (int r = 0; r < rows_; ++r) {
    for (int c = 0; c < cols_; ++c) {
      if (surface_h[Index(c, r)] != kNoSurface) continue;
      double sum = 0.0;
      int n = 0;
      auto probe = [&](int dc, int dr) {
        for (int cc = c + dc, rr = r + dr; cc >= 0 && cc < cols_ && rr >= 0 && rr < rows_; cc += dc, rr += dr) {
          if (surface_h[Index(cc, rr)] != kNoSurface) {
            sum += surface_h[Index(cc, rr)];
            ++n;
            return;
          }
        }
      };
      probe(1, 0), probe(-1, 0), probe(0, 1), probe(0, -1);
      if (n > 0) filled[Index(c, r)] = sum / n;
    }
  }
  surface = std::move(filled);
}

void Cloth::ApplyGravity() {
  const double step = options_.gravity * options_.time_step * options_.time_step;
  const double keep = 1.0 - options_.damping;
  for (std::size_t i = 0; i < height.size(); ++i) {
    if (!movable[i]) continue;
    const double h = height[i];
    height[i] = h + (h - old_height[i]) * keep - step;
    old_height[i] = h;
  }
}

void Cloth::SatisfyConstraints() {
  // `rigidness` relaxation passes folded into one: a spring to a fixed neighbour closes
  // 1 - 0.5^n of the height gap, between two movable particles each moves half of that.
  const double single = 1.0 - std::pow(0.5, options_.rigidness);
  const double both = 0.5 * single;
  auto relax = [&](int a, int b) {
    const double gap = height[b] - height[a];
    if (movable[a] && movable[b]) {
      height[a] += both * gap;
      height[b] -= both * gap;
    } else if (movable[a]) {
      height[a] += single * gap;
    } else if (movable[b]) {
      height[b] -= single * gap;
    }
  };
  for (int r = 0; r < rows_; ++r) {
    for (int c = 0; c + 1 < cols_; ++c) relax(Index(c, r), Index(c + 1, r));
  }
  for (int r = 0; r + 1 < rows_; ++r) {
    for (int c = 0; c < cols_; ++c) relax(Index(c, r), Index(c, r + 1));
  }
}

void Cloth::Collide() {
  for (std::size_t i = 0; i < height.size(); ++i) {
    if (movable[i] && height[i] < surface[i]) {
      height[i] = old_height[i] = surface[i];
      movable[i] = 0;
    }
  }
}

void Cloth::SmoothSlopes() {
  // Particles left hanging next to settled ones over a surface that continues smoothly
  // (ramps, shallow steps) are put on the surface; this spreads across the whole slope.
  std::deque<int> queue;
  for (int i = 0; i < static_cast<int>(movable.size()); ++i) {
    if (!movable[i]) queue.push_back(i);
  }
  while (!queue.empty()) {
    const int p = queue.front();
    queue.pop_front();
    const int c = p % cols_, r = p / cols_;
    const int next[4][2] = {{c + 1, r}, {c - 1, r}, {c, r + 1}, {c, r - 1}};
    for (const auto& n : next) {
      if (n[0] < 0 || n[0] >= cols_ || n[1] < 0 || n[1] >= rows_) continue;
      const int q = Index(n[0], n[1]);
      if (!movable[q] || surface[q] == kNoSurface) continue;
      if (std::abs(surface[q] - surface[p]) >= options_.smoothing_height) continue;
      height[q] = old_height[q] = surface[q];
      movable[q] = 0;
      queue.push_back(q);
    }
  }
}

void Cloth::SettleLevels() {
  // The cloth bridges a raised floor held up at both ends (a dock against a wall whose base
  // is floor level). Groups of hanging particles over a surface that is continuous and large
  // are another level; small ones (the top of a machine) are not.
  const double res = options_.cloth_resolution;
  const std::size_t min_cells = static_cast<std::size_t>(std::ceil(options_.min_level_area / (res * res)));
  if (options_.min_level_area <= 0.0) return;
  auto hanging = [&](int i) {
    return movable[i] && surface[i] != kNoSurface && height[i] - surface[i] > options_.class_threshold;
  };
  std::vector<std::uint8_t> seen(height.size(), 0);
  std::vector<int> group, stack;
  for (int start = 0; start < static_cast<int>(height.size()); ++start) {
    if (seen[start] || !hanging(start)) continue;
    group.clear();
    stack.assign(1, start);
    seen[start] = 1;
    while (!stack.empty()) {
      const int p = stack.back();
      stack.pop_back();
      group.push_back(p);
      const int c = p % cols_, r = p / cols_;
      const int next[4][2] = {{c + 1, r}, {c - 1, r}, {c, r + 1}, {c, r - 1}};
      for (const auto& nb : next) {
        if (nb[0] < 0 || nb[0] >= cols_ || nb[1] < 0 || nb[1] >= rows_) continue;
        const int q = Index(nb[0], nb[1]);
        if (seen[q] || !hanging(q) || std::abs(surface[q] - surface[p]) >= options_.smoothing_height) continue;
        seen[q] = 1;
        stack.push_back(q);
      }
    }
    if (group.size() < min_cells) continue;
    for (int p : group) {
      height[p] = old_height[p] = surface[p];
      movable[p] = 0;
    }
  }
}

int Cloth::Simulate() {
  int step = 0;
  while (step < options_.iterations) {
    ++step;
    ApplyGravity();
    SatisfyConstraints();
    Collide();
    double max_move = 0.0;
    bool any_movable = false;
    for (std::size_t i = 0; i < height.size(); ++i) {
      if (!movable[i]) continue;
      any_movable = true;
      max_move = std::max(max_move, std::abs(height[i] - old_height[i]));
    }
    if (!any_movable || max_move < options_.convergence) break;
  }
  return step;
}

double Cloth::HeightAt(double x, double y) const {
  if (cols_ == 0 || rows_ == 0) return std::numeric_limits<double>::quiet_NaN();
  const double res = options_.cloth_resolution;
  const double fx = std::clamp((x - origin_.x()) / res, 0.0, cols_ - 1.0);
  const double fy = std::clamp((y - origin_.y()) / res, 0.0, rows_ - 1.0);
  const int c0 = std::min(static_cast<int>(fx), std::max(0, cols_ - 2));
  const int r0 = std::min(static_cast<int>(fy), std::max(0, rows_ - 2));
  const int c1 = std::min(c0 + 1, cols_ - 1), r1 = std::min(r0 + 1, rows_ - 1);
  const double tx = fx - c0, ty = fy - r0;
  const double top = height[Index(c0, r0)] * (1 - tx) + height[Index(c1, r0)] * tx;
  const double bottom = height[Index(c0, r1)] * (1 - tx) + height[Index(c1, r1)] * tx;
  return top * (1 - ty) + bottom * ty;
}

CsfResult RunCsf(const CsfOptions& options, const std::vector<Eigen::Vector3f>& points, bool from_below) {
  options.Check();
  CsfResult result;
  result.sign = from_below ? -1.0 : 1.0;
  result.surface.assign(points.size(), 0);
  result.distance.assign(points.size(), std::numeric_limits<float>::infinity());
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector2d hi = -lo;
  double top = -std::numeric_limits<double>::infinity();
  for (const auto& p : points) {
    if (!p.allFinite()) continue;
    lo = lo.cwiseMin(p.head<2>().cast<double>());
    hi = hi.cwiseMax(p.head<2>().cast<double>());
    top = std::max(top, result.sign * p.z());
  }
  if (!std::isfinite(top)) return result;

  const double res = options.cloth_resolution;
  const Eigen::Vector2d origin = lo - Eigen::Vector2d::Constant(res);
  const double cols_d = std::ceil((hi.x() - lo.x()) / res) + 3, rows_d = std::ceil((hi.y() - lo.y()) / res) + 3;
  MAVIS_CHECK_INPUT(cols_d * rows_d <= 5e7,
                    "csf: cloud extent {:.4g} x {:.4g} m needs {:.3g} particles at cloth_resolution {} m; raise "
                    "the resolution or look for stray points",
                    hi.x() - lo.x(), hi.y() - lo.y(), cols_d * rows_d, res);
  const int cols = static_cast<int>(cols_d), rows = static_cast<int>(rows_d);
  result.cloth = Cloth(options, origin, cols, rows, top + 0.05);
  Cloth& cloth = result.cloth;

  std::vector<double> surface(static_cast<std::size_t>(cols) * rows, Cloth::kNoSurface);
  for (const auto& p : points) {
    if (!p.allFinite()) continue;
    const int c = static_cast<int>(std::lround((p.x() - origin.x()) / res));
    const int r = static_cast<int>(std::lround((p.y() - origin.y()) / res));
    double& s = surface[cloth.Index(c, r)];
    s = std::max(s, result.sign * p.z());
  }
  cloth.SetSurface(surface);
  cloth.Simulate();
  cloth.SettleLevels();
  if (options.slope_smoothing) cloth.SmoothSlopes();

  ParallelFor(points.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const auto& p = points[i];
      if (!p.allFinite()) continue;
      const double h = result.sign * p.z();
      // Bilinear cloth height, or any of the 4 particles around the point: a step between
      // floor levels would otherwise lose the strip of floor within one cell of the edge.
      double d = std::abs(h - cloth.HeightAt(p.x(), p.y()));
      const int c0 = std::clamp(static_cast<int>((p.x() - origin.x()) / res), 0, cols - 1);
      const int r0 = std::clamp(static_cast<int>((p.y() - origin.y()) / res), 0, rows - 1);
      for (int c = c0; c <= std::min(c0 + 1, cols - 1); ++c) {
        for (int r = r0; r <= std::min(r0 + 1, rows - 1); ++r) d = std::min(d, std::abs(h - cloth.height[cloth.Index(c, r)]));
      }
      result.distance[i] = static_cast<float>(d);
      result.surface[i] = d < options.class_threshold;
    }
  }, 4096);
  return result;
}

}  // namespace mavis
