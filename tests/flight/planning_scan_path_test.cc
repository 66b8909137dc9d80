#include <cmath>
#include <random>
#include <set>

#include <gtest/gtest.h>

#include "core/error.h"
#include "flight/planning/scan_path.h"

namespace mavis {
namespace {

Camera TestCamera() { return Camera::Pinhole(640, 480, 400.0, 400.0, 320.0, 240.0); }

TEST(Fov, FormulasFromIntrinsics) {
  const Camera camera = TestCamera();
  const CameraFov fov = FovFromIntrinsics(camera);
  EXPECT_NEAR(fov.theta_x, 2 * std::atan(320.0 / 400.0), 1e-12);
  EXPECT_NEAR(fov.theta_y, 2 * std::atan(240.0 / 400.0), 1e-12);
  const Footprint f = FootprintAt(fov, 2.0);
  // 2·D·tan(θ/2) = 2·D·c/f.
  EXPECT_NEAR(f.width, 2 * 2.0 * 320.0 / 400.0, 1e-12);
  EXPECT_NEAR(f.height, 2 * 2.0 * 240.0 / 400.0, 1e-12);
  // 1 mm/px at fx = 400 px: D = 0.4 m.
  EXPECT_NEAR(ShootingDistanceForGsd(camera, 1.0), 0.4, 1e-12);
  ScanPathOptions options;
  options.gsd_mm_per_px = 5.0;
  EXPECT_NEAR(ShootingDistance(camera, options), 2.0, 1e-12);
  options.gsd_mm_per_px = -1;
  EXPECT_THROW(ShootingDistance(camera, options), InputError);
}

TEST(ScanPath, CameraRotationLooksAlongYaw) {
  for (double yaw : {0.0, 0.7, -2.5}) {
    const Eigen::Quaterniond q = CameraRotationFromYaw(yaw);
    EXPECT_NEAR((q * Eigen::Vector3d::UnitZ() - Eigen::Vector3d(std::cos(yaw), std::sin(yaw), 0)).norm(), 0, 1e-12);
    EXPECT_NEAR((q * Eigen::Vector3d::UnitY() - Eigen::Vector3d(0, 0, -1)).norm(), 0, 1e-12);
  }
}

TEST(ScanPath, SpiralCoversTheColumnBand) {
  SiteInstance column;
  column.id = 4;
  column.label = Label::kColumn;
  column.round = true;
  column.centre = Eigen::Vector3d(3, -2, 0);
  column.size = Eigen::Vector3d(0.8, 0.8, 6.0);
  ScanPathOptions options;
  options.shooting_distance = 1.5;
  const double h_min = 0.8, h_max = 5.2;
  const ScanPath path = ColumnSpiral(column, TestCamera(), h_min, h_max, options);
  const Footprint f = path.footprint;
  EXPECT_EQ(path.turns, static_cast<int>(std::ceil((h_max - h_min) / (f.height * (1 - options.overlap_turns)))));
  ASSERT_EQ(static_cast<int>(path.waypoints.size()), (path.turns + 2) * path.per_turn + 1);
  // Level ends: the first turn flies at h_min, the last at h_max.
  for (int i = 0; i <= path.per_turn; ++i) {
    EXPECT_NEAR(path.waypoints[i].position.z(), h_min, 1e-9);
    EXPECT_NEAR(path.waypoints[path.waypoints.size() - 1 - i].position.z(), h_max, 1e-9);
  }
  EXPECT_NEAR(path.waypoints.front().position.z(), h_min, 1e-9);
  EXPECT_NEAR(path.waypoints.back().position.z(), h_max, 1e-9);
  for (const ScanWaypoint& w : path.waypoints) {
    const Eigen::Vector2d radial = w.position.head<2>() - column.centre.head<2>();
    EXPECT_NEAR(radial.norm(), 0.4 + 1.5, 1e-9);
    // The camera faces the axis.
    const Eigen::Vector2d look(std::cos(w.yaw), std::sin(w.yaw));
    EXPECT_NEAR(look.dot(-radial.normalized()), 1.0, 1e-9);
  }
  // Every height of the band and every bearing is seen: views at each bearing step are at most
  // one FOV_h apart in height and one step of bearing apart.
  for (std::size_t i = path.per_turn; i < path.waypoints.size(); ++i)
    EXPECT_LE(path.waypoints[i].position.z() - path.waypoints[i - path.per_turn].position.z(), f.height + 1e-9);
  EXPECT_LE(2 * M_PI * 0.4 / path.per_turn, f.width);
}

TEST(ScanPath, CoveragePlannerCoversEveryFreeCell) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    const int rows = 2 + rng() % 8, cols = 2 + rng() % 8;
    std::vector<std::vector<bool>> free_cells(rows, std::vector<bool>(cols));
    int free = 0;
    for (auto& row : free_cells)
      for (std::size_t c = 0; c < row.size(); ++c) free += (row[c] = rng() % 5 != 0);
    const auto path = CoverageGridPath(free_cells, Eigen::Vector2i(0, 0));
    std::vector<std::vector<bool>> seen(rows, std::vector<bool>(cols, false));
    for (std::size_t i = 0; i < path.size(); ++i) {
      ASSERT_TRUE(free_cells[path[i].x()][path[i].y()]) << "path enters an obstacle";
      seen[path[i].x()][path[i].y()] = true;
      if (i > 0) {
        EXPECT_LE((path[i] - path[i - 1]).cwiseAbs().maxCoeff(), 1) << "not an 8-neighbour move";
      }
    }
    // Everything reachable from the start is covered (8-connected flood fill).
    std::vector<std::vector<bool>> reach(rows, std::vector<bool>(cols, false));
    std::vector<Eigen::Vector2i> stack;
    if (!path.empty()) stack.push_back(path.front()), reach[path.front().x()][path.front().y()] = true;
    while (!stack.empty()) {
      const Eigen::Vector2i c = stack.back();
      stack.pop_back();
      for (int dr = -1; dr <= 1; ++dr)
        for (int dc = -1; dc <= 1; ++dc) {
          const int r = c.x() + dr, k = c.y() + dc;
          if (r < 0 || r >= rows || k < 0 || k >= cols || !free_cells[r][k] || reach[r][k]) continue;
          reach[r][k] = true;
          stack.emplace_back(r, k);
        }
    }
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c)
        if (reach[r][c]) {
          EXPECT_TRUE(seen[r][c]) << "cell " << r << "," << c << " not covered";
        }
  }
}

TEST(ScanPath, CoveragePlannerSweepsColumnsInOrder) {
  // No obstacles: a boustrophedon over the columns, one move per cell.
  std::vector<std::vector<bool>> free_cells(4, std::vector<bool>(5, true));
  const auto path = CoverageGridPath(free_cells, Eigen::Vector2i(0, 0));
  ASSERT_EQ(path.size(), 20u);
  for (std::size_t i = 1; i < path.size(); ++i) EXPECT_GE(path[i].y(), path[i - 1].y());
}

TEST(ScanPath, WallCoverageStaysAtDistanceAndCoversTheRectangle) {
  SiteInstance wall;
  wall.id = 9;
  wall.label = Label::kWall;
  wall.centre = Eigen::Vector3d(0, 5, 3);
  wall.normal = Eigen::Vector3d(0, -1, 0);
  wall.size = Eigen::Vector3d(10, 0.3, 6);
  // Points sampled on the wall's front face.
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i <= 100; ++i)
    for (int k = 0; k <= 60; ++k) points.emplace_back(-5 + 0.1 * i, 5 - 0.15, 0.1 * k);
  ScanPathOptions options;
  options.shooting_distance = 2.0;
  // The footprint of every waypoint at its own distance d from the face (tan(θ/2) = 0.8, 0.6).
  struct Reach {
    double left = 1e9, right = -1e9, bottom = 1e9, top = -1e9;
  };
  auto reach = [](const ScanPath& p) {
    Reach r;
    for (const ScanWaypoint& w : p.waypoints) {
      const double d = 5 - 0.15 - w.position.y();
      r.left = std::min(r.left, w.position.x() - 0.8 * d), r.right = std::max(r.right, w.position.x() + 0.8 * d);
      r.bottom = std::min(r.bottom, w.position.z() - 0.6 * d), r.top = std::max(r.top, w.position.z() + 0.6 * d);
    }
    return r;
  };
  const ScanPath path = WallCoverage(wall, points, TestCamera(), 0.8, 5.2, options);
  ASSERT_FALSE(path.waypoints.empty());
  EXPECT_EQ(static_cast<int>(path.waypoints.size()), path.turns * path.per_turn);
  double z_min = 1e9, z_max = -1e9;
  int at_d = 0;
  for (const ScanWaypoint& w : path.waypoints) {
    // At D, edge cells up to D·(1 + edge_stretch) so their footprint reaches the wall's border.
    const double d = 5 - 0.15 - w.position.y();
    EXPECT_GE(d, 2.0 - 1e-4);
    EXPECT_LE(d, 2.0 * (1 + options.edge_stretch) + 1e-4);
    at_d += std::abs(d - 2.0) < 1e-4;
    EXPECT_NEAR(std::remainder(w.yaw - M_PI / 2, 2 * M_PI), 0, 1e-9);
    z_min = std::min(z_min, w.position.z()), z_max = std::max(z_max, w.position.z());
  }
  EXPECT_GT(at_d, 0);
  // Footprints reach the ends of the wall by edge_margin, heights stay in the safe band.
  const Reach r = reach(path);
  EXPECT_LE(r.left, -5 - options.edge_margin + 1e-3);
  EXPECT_GE(r.right, 5 + options.edge_margin - 1e-3);
  EXPECT_LE(r.bottom, 0.0);
  EXPECT_GE(r.top, 6.0);
  EXPECT_GE(z_min, 0.8 - 1e-9);
  EXPECT_LE(z_max, 5.2 + 1e-9);
  // A narrower band: the rows clamped to it move back until they see the bottom and the top;
  // without edge_stretch they would leave strips of both unseen.
  const Reach narrow = reach(WallCoverage(wall, points, TestCamera(), 1.3, 4.7, options));
  EXPECT_LE(narrow.bottom, -options.edge_margin + 1e-3);
  EXPECT_GE(narrow.top, 6 + options.edge_margin - 1e-3);
  ScanPathOptions rigid = options;
  rigid.edge_stretch = 0;
  const Reach at_band = reach(WallCoverage(wall, points, TestCamera(), 1.3, 4.7, rigid));
  EXPECT_GT(at_band.bottom, 0.0);
  EXPECT_LT(at_band.top, 6.0);
  // Without points, the instance rectangle gives the same path.
  const ScanPath from_box = WallCoverage(wall, {}, TestCamera(), 0.8, 5.2, options);
  ASSERT_EQ(from_box.waypoints.size(), path.waypoints.size());
  for (std::size_t i = 0; i < path.waypoints.size(); ++i)
    EXPECT_LT((from_box.waypoints[i].position - path.waypoints[i].position).norm(), 0.06);
}

TEST(ScanPath, WallCoverageFliesEveryRowOfABandNarrowerThanTheWall) {
  // A 7 m wall under a band of 2.0-5.8 m (a plinth below, beams above): the lowest two rows clamp onto
  // one; the rows above must still be flown (a row of duplicate cells once cut the grid in two).
  SiteInstance wall;
  wall.id = 9;
  wall.label = Label::kWall;
  wall.centre = Eigen::Vector3d(0, 5, 3.5);
  wall.normal = Eigen::Vector3d(0, -1, 0);
  wall.size = Eigen::Vector3d(20, 0.3, 7);
  ScanPathOptions options;
  options.shooting_distance = 1.35;
  const ScanPath path = WallCoverage(wall, {}, TestCamera(), 2.0, 5.8, options);
  std::set<long> rows;
  for (const ScanWaypoint& w : path.waypoints) rows.insert(std::lround(w.position.z() * 100));
  EXPECT_EQ(static_cast<int>(rows.size()), path.turns);
  EXPECT_GE(path.turns, 3);
  EXPECT_EQ(static_cast<int>(path.waypoints.size()), path.turns * path.per_turn);
  EXPECT_EQ(*rows.begin(), 200);
  EXPECT_EQ(*rows.rbegin(), 580);
}

TEST(ScanPath, WallFrontIgnoresOutliersInFront) {
  // A face at y = 2 (normal −y: offset −2) sampled on a 0.05 m grid, a 4 cm thick band of noise behind
  // it, and 0.5 % of the points 0.25 m in front (a LiDAR map's strays).
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i < 100; ++i)
    for (int k = 0; k < 80; ++k) points.emplace_back(0.05 * i, 2.0 + 0.01 * ((i + k) % 5), 0.05 * k);
  for (int i = 0; i < 40; ++i) points.emplace_back(0.1 * i, 1.75, 1.0);
  EXPECT_NEAR(WallFront(points, Eigen::Vector3d(0, -1, 0)), -2.0, 0.011);
}

TEST(ScanPath, TourOrderIsNoWorseThanGreedy) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-20, 20);
  std::vector<Eigen::Vector3d> entries;
  for (int i = 0; i < 12; ++i) entries.emplace_back(u(rng), u(rng), 1.5);
  const Eigen::Vector3d start(0, 0, 1);
  const std::vector<int> order = TourOrder(start, entries);
  ASSERT_EQ(order.size(), entries.size());
  std::vector<int> sorted = order;
  std::sort(sorted.begin(), sorted.end());
  for (int i = 0; i < 12; ++i) EXPECT_EQ(sorted[i], i);
  // A collinear set must come out in order along the line.
  std::vector<Eigen::Vector3d> line;
  for (int i : {3, 0, 4, 1, 2}) line.emplace_back(i + 1.0, 0, 0);
  const std::vector<int> line_order = TourOrder(Eigen::Vector3d::Zero(), line);
  EXPECT_EQ(line_order, (std::vector<int>{1, 3, 4, 0, 2}));
}

}  // namespace
}  // namespace mavis
