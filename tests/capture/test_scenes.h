// Small sites built in code for the capture tests: exact geometry, known labels.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "datasets/site.h"

namespace mavis::testing {

// Adds an axis-aligned quad (4 vertices, 2 faces) spanning corner + s*a + t*b, s,t in [0,1].
inline void AddQuad(Site& site, const Eigen::Vector3f& corner, const Eigen::Vector3f& a, const Eigen::Vector3f& b,
                    Label label, int instance, int material, float uv_scale = 1.0f) {
  SiteMesh& m = site.mesh;
  const int base = static_cast<int>(m.vertices.size());
  const Eigen::Vector3f p[4] = {corner, corner + a, corner + a + b, corner + b};
  const float la = a.norm() * uv_scale, lb = b.norm() * uv_scale;
  const Eigen::Vector2f uv[4] = {{0, 0}, {la, 0}, {la, lb}, {0, lb}};
  for (int i = 0; i < 4; ++i) {
    m.vertices.push_back(p[i]);
    m.uv.push_back(uv[i]);
  }
  for (const Eigen::Vector3i& f : {Eigen::Vector3i(base, base + 1, base + 2), Eigen::Vector3i(base, base + 2, base + 3)}) {
    m.faces.push_back(f);
    m.face_label.push_back(static_cast<std::uint8_t>(label));
    m.face_instance.push_back(instance);
    m.face_material.push_back(static_cast<std::uint16_t>(material));
  }
}

inline Material SolidMaterial(const std::string& name, cv::Scalar bgr) {
  return {name, cv::Mat(4, 4, CV_8UC3, bgr), 1.0};
}

// A random-dot texture (seeded) that gives plenty of corners.
inline Material NoiseMaterial(const std::string& name, int seed) {
  cv::Mat small(64, 64, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(small, cv::RNG::UNIFORM, 20, 235);
  cv::Mat tex;
  cv::resize(small, tex, cv::Size(256, 256), 0, 0, cv::INTER_NEAREST);
  return {name, tex, 1.0};
}

// An axis-aligned box column (4 sides) of size w x d x h standing on z = 0 at (cx, cy).
inline void AddBoxColumn(Site& site, float cx, float cy, float w, float d, float h, int instance, int material) {
  const Eigen::Vector3f lo(cx - w / 2, cy - d / 2, 0);
  const Eigen::Vector3f ex(w, 0, 0), ey(0, d, 0), ez(0, 0, h);
  AddQuad(site, lo, ex, ez, Label::kColumn, instance, material);
  AddQuad(site, lo + ex, ey, ez, Label::kColumn, instance, material);
  AddQuad(site, lo + ex + ey, -ex, ez, Label::kColumn, instance, material);
  AddQuad(site, lo + ey, -ey, ez, Label::kColumn, instance, material);
  SiteInstance column;
  column.id = instance;
  column.label = Label::kColumn;
  column.centre = Eigen::Vector3d(cx, cy, 0);
  column.size = Eigen::Vector3d(w, d, h);
  column.bbox_min = lo.cast<double>();
  column.bbox_max = (lo + ex + ey + ez).cast<double>();
  site.instances.push_back(column);
}

// A 20 x 12 x 5 m hall: textured floor, roof and four walls, one textured column at (10, 6).
inline Site MakeHall() {
  Site site;
  site.preset = "test-hall";
  site.bounds_min = Eigen::Vector3d(0, 0, 0);
  site.bounds_max = Eigen::Vector3d(20, 12, 5);
  site.materials = {NoiseMaterial("floor", 1), NoiseMaterial("wall", 2), NoiseMaterial("column", 3),
                    NoiseMaterial("roof", 4)};
  AddQuad(site, {0, 0, 0}, {20, 0, 0}, {0, 12, 0}, Label::kGround, -1, 0);
  AddQuad(site, {0, 0, 5}, {20, 0, 0}, {0, 12, 0}, Label::kRoof, -1, 3);
  AddQuad(site, {0, 0, 0}, {20, 0, 0}, {0, 0, 5}, Label::kWall, 10, 1);
  AddQuad(site, {20, 0, 0}, {0, 12, 0}, {0, 0, 5}, Label::kWall, 11, 1);
  AddQuad(site, {20, 12, 0}, {-20, 0, 0}, {0, 0, 5}, Label::kWall, 12, 1);
  AddQuad(site, {0, 12, 0}, {0, -12, 0}, {0, 0, 5}, Label::kWall, 13, 1);
  AddBoxColumn(site, 10, 6, 0.6f, 0.6f, 5, 1, 2);
  return site;
}

}  // namespace mavis::testing
