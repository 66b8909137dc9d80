// Stand-ins of the stage results a report reads (segment, plan, fly, splat), laid out as in a
// work folder, with figures whose true values the tests know.
#pragma once

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "core/fs.h"
#include "core/ply.h"
#include "datasets/site.h"
#include "datasets/tum.h"

namespace mavis::test {

inline void WriteManifest(const std::filesystem::path& dir, const std::string& stage, const std::string& type,
                          const nlohmann::json& extra) {
  nlohmann::json m = {{"format", "mavis-manifest"}, {"format_version", 2}, {"stage", stage}, {"type", type},
                      {"key", std::string(64, 'a')}, {"timings", {{"seconds", 1.5}}},
                      {"metrics", {{"psnr", 25.0}, {"ssim", 0.8}, {"gaussians", 4000}, {"test_views", 1}}}};
  m.update(extra);
  std::filesystem::create_directories(dir);
  WriteFileAtomic(dir / "manifest.json", m.dump(2));
}

struct FlightStandIn {
  std::filesystem::path segment, plan, fly;
};

// A 10 x 8 m room: a floor, a wall (instance 3) along y = 7 and a square column (instance 7) at
// (4, 3); a plan that scans both; a 40 s flight on a circle around the column, flown 2 cm off
// the reference in x throughout, the column covered 97 %, the wall 85 %.
inline FlightStandIn WriteFlightStandIn(const std::filesystem::path& work) {
  namespace fs = std::filesystem;
  FlightStandIn out{work / "segment" / std::string(64, 'e'), work / "plan" / std::string(64, 'f'),
                    work / "fly" / std::string(64, '9')};
  WriteManifest(out.segment, "segment", "segment", {{"metrics", {{"instances", {{"column", 1}, {"wall", 1}}}}}});
  std::vector<float> x, y, z;
  std::vector<std::uint8_t> label;
  std::vector<std::int32_t> instance;
  const auto add = [&](double px, double py, double pz, Label l, int id) {
    x.push_back(float(px)), y.push_back(float(py)), z.push_back(float(pz));
    label.push_back(std::uint8_t(l)), instance.push_back(id);
  };
  for (double px = 0; px <= 10; px += 0.1)
    for (double py = 0; py <= 8; py += 0.1) add(px, py, 0, Label::kGround, -1), add(px, py, 4, Label::kRoof, -1);
  for (double px = 1; px <= 9; px += 0.05) add(px, 7, 1, Label::kWall, 3);
  for (double a = 0; a < 2 * M_PI; a += 0.05) add(4 + 0.3 * std::cos(a), 3 + 0.3 * std::sin(a), 1, Label::kColumn, 7);
  PlyData ply;
  PlyElement& v = ply.Add("vertex");
  v.Set("x", x), v.Set("y", y), v.Set("z", z), v.Set("label", label), v.Set("instance", instance);
  WritePly(out.segment / "segments.ply", ply);

  WriteManifest(out.plan, "plan", "plan", {{"inputs", {{"segment", {{"stage", "segment"}, {"key", std::string(64, 'e')}}}}}});
  std::vector<TimedPose> scan;
  for (int i = 0; i <= 40; ++i) {
    const double a = i * 2 * M_PI / 40;
    scan.push_back({double(i), Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(4 + 1.5 * std::cos(a), 3 + 1.5 * std::sin(a), 1))});
  }
  WriteTum(out.plan / "paths" / "7.tum", scan);
  const nlohmann::json plan = {
      {"order",
       {{{"instance", {{"id", 7}, {"class", "column"}, {"centre", {4, 3, 0}}, {"size", {0.6, 0.6, 4}}, {"yaw", 0.0}, {"round", false}}},
         {"path", "paths/7.tum"},
         {"transit", {{1, 1, 1}, {5.5, 3, 1}}}},
        {{"instance", {{"id", 3}, {"class", "wall"}, {"centre", {5, 7, 2}}, {"size", {8, 0.2, 4}}, {"yaw", 0.0}, {"round", false}}},
         {"path", "paths/3.tum"}}}}};
  WriteFileAtomic(out.plan / "plan.json", plan.dump(2));

  const nlohmann::json flight = {
      {"collisions", 0},
      {"duration", 40.0},
      {"coverage", {{"min", 0.85}}},
      {"instances",
       {{{"id", 7}, {"class", "column"}, {"coverage", 0.97}, {"scanned", true}, {"frames", 80}, {"scan", {{"start", 2.0}, {"end", 30.0}, {"length", 9.4}}}},
        {{"id", 3}, {"class", "wall"}, {"coverage", 0.85}, {"scanned", true}, {"frames", 20}, {"scan", {{"start", 31.0}, {"end", 39.0}, {"length", 8.0}}}}}}};
  WriteManifest(out.fly, "fly", "fly",
                {{"metrics", flight}, {"inputs", {{"plan", {{"stage", "plan"}, {"key", std::string(64, 'f')}}}}}});
  std::vector<TimedPose> reference, body;
  for (int i = 0; i <= 4000; ++i) {
    const double t = 0.01 * i, a = t * 2 * M_PI / 40;
    const Eigen::Vector3d p(4 + 1.5 * std::cos(a), 3 + 1.5 * std::sin(a), 1);
    reference.push_back({t, Rigid3d(Eigen::Quaterniond::Identity(), p)});
    if (i % 2 == 0) body.push_back({t, Rigid3d(Eigen::Quaterniond::Identity(), p + Eigen::Vector3d(0.02, 0, 0))});
  }
  WriteTum(out.fly / "log" / "reference_body.tum", reference);
  WriteTum(out.fly / "log" / "body_gt.tum", body);
  return out;
}

}  // namespace mavis::test
