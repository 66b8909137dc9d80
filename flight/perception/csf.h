// Cloth Simulation Filter (Zhang et al. 2016): separates the lowest (or highest) surface of a cloud.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <limits>
#include <vector>

#include <Eigen/Core>

namespace mavis {

struct CsfOptions {
  double cloth_resolution = 0.5;  // particle spacing, m
  int rigidness = 3;              // 1 steep terrain .. 3 flat floors; constraint strength per step
  double time_step = 0.65;        // Verlet time step (reference value)
  double class_threshold = 0.5;   // points this close (m) to the settled cloth are surface points
  int iterations = 500;           // upper bound of simulation steps
  bool slope_smoothing = true;    // snap hanging particles over continuous slopes (ramps, steps)
  double gravity = 0.2;           // reference acceleration, cloth units per step^2
  double damping = 0.01;          // share of velocity lost per step
  double smoothing_height = 0.3;  // m, largest surface step between cells that slope smoothing bridges
  double convergence = 0.005;     // m, stop when no movable particle moves more per step
  double min_level_area = 6.0;    // m^2, a flat surface the cloth hangs over that is at least this
                                  // large is a floor level of its own (raised dock, mezzanine); 0 = off
  void Check() const;             // throws InputError naming the bad field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(CsfOptions, cloth_resolution, rigidness, time_step,
                                                class_threshold, iterations, slope_smoothing, gravity, damping,
                                                smoothing_height, convergence, min_level_area)

// The cloth over an upside-down cloud: heights `h` grow towards the cloth's start, so the
// cloth falls to lower h and stops on the highest h in each cell (the filtered surface).
class Cloth {
 public:
  static constexpr double kNoSurface = -std::numeric_limits<double>::infinity();

  Cloth() = default;
  Cloth(const CsfOptions& options, Eigen::Vector2d origin, int cols, int rows, double start_height);

  // Highest h of the points falling in each particle's cell (kNoSurface where empty, then
  // filled from the nearest non-empty particles along its row and column).
  void SetSurface(const std::vector<double>& surface_h);

  void ApplyGravity();        // one Verlet step of the movable particles
  void SatisfyConstraints();  // springs to the 4 neighbours, vertical only, `rigidness` strong
  void Collide();             // particles below the surface are put on it and stop moving
  void SmoothSlopes();        // post-processing of particles that hang over continuous slopes
  void SettleLevels();        // hanging particles over large continuous surfaces are put on them
  int Simulate();             // runs to convergence; returns steps taken

  double HeightAt(double x, double y) const;  // bilinear cloth height
  int Index(int col, int row) const { return row * cols_ + col; }
  int cols() const { return cols_; }
  int rows() const { return rows_; }
  const Eigen::Vector2d& origin() const { return origin_; }

  std::vector<double> height, old_height, surface;
  std::vector<std::uint8_t> movable;

 private:
  CsfOptions options_;
  Eigen::Vector2d origin_ = Eigen::Vector2d::Zero();
  int cols_ = 0, rows_ = 0;
};

struct CsfResult {
  std::vector<std::uint8_t> surface;  // 1 for points within class_threshold of the cloth
  std::vector<float> distance;        // |point - cloth| along z, m (infinity when not finite)
  double SurfaceZAt(double x, double y) const { return sign * cloth.HeightAt(x, y); }
  Cloth cloth;
  double sign = -1.0;                 // z = sign * h
};

// Ground when `from_below` (the cloud is inverted, as in the paper), else the roof
// (the z-flipped problem: the cloth falls onto the highest surface). Non-finite points are
// never surface points. Throws InputError on bad options; an empty cloud gives an empty result.
CsfResult RunCsf(const CsfOptions& options, const std::vector<Eigen::Vector3f>& points, bool from_below);

}  // namespace mavis
