#include "datasets/mesh_sampling.h"

#include <algorithm>
#include <cmath>
#include <random>

#include <Eigen/Geometry>

#include "core/error.h"

namespace mavis {
namespace {

double Unit(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

LabelledCloud Sample(const SiteMesh& mesh, const std::vector<std::size_t>& faces, const MeshSamplingOptions& options) {
  std::vector<double> cdf(faces.size());
  double total = 0;
  for (std::size_t i = 0; i < faces.size(); ++i) {
    const Eigen::Vector3i& f = mesh.faces[faces[i]];
    const Eigen::Vector3d a = mesh.vertices[f[0]].cast<double>(), b = mesh.vertices[f[1]].cast<double>(),
                          c = mesh.vertices[f[2]].cast<double>();
    total += 0.5 * (b - a).cross(c - a).norm();
    cdf[i] = total;
  }
  LabelledCloud cloud;
  const auto n = static_cast<std::size_t>(std::llround(total * options.density));
  if (faces.empty() || n == 0) return cloud;
  cloud.points.reserve(n);
  cloud.label.reserve(n);
  cloud.instance.reserve(n);
  std::mt19937_64 rng(static_cast<std::uint64_t>(options.seed) * 0x9E3779B97F4A7C15ull + 1);
  for (std::size_t k = 0; k < n; ++k) {
    const double pick = Unit(rng) * total;
    const std::size_t i = std::min<std::size_t>(std::upper_bound(cdf.begin(), cdf.end(), pick) - cdf.begin(), faces.size() - 1);
    const std::size_t face = faces[i];
    const Eigen::Vector3i& f = mesh.faces[face];
    // Uniform on a triangle: the square root folds the unit square onto it without bias.
    const double r1 = std::sqrt(Unit(rng)), r2 = Unit(rng);
    const Eigen::Vector3f p = static_cast<float>(1 - r1) * mesh.vertices[f[0]] +
                              static_cast<float>(r1 * (1 - r2)) * mesh.vertices[f[1]] +
                              static_cast<float>(r1 * r2) * mesh.vertices[f[2]];
    cloud.points.push_back(p);
    cloud.label.push_back(mesh.face_label[face]);
    cloud.instance.push_back(mesh.face_instance[face]);
  }
  return cloud;
}

}  // namespace

void MeshSamplingOptions::Check() const {
  MAVIS_CHECK_INPUT(std::isfinite(density) && density > 0 && density <= 1e6,
                    "mesh sampling: density {} points/m^2 must be in (0, 1e6]", density);
  MAVIS_CHECK_INPUT(std::isfinite(crop_margin) && crop_margin >= 0, "mesh sampling: crop_margin {} must be >= 0",
                    crop_margin);
}

LabelledCloud SampleMesh(const SiteMesh& mesh, const MeshSamplingOptions& options) {
  options.Check();
  std::vector<std::size_t> faces(mesh.faces.size());
  for (std::size_t i = 0; i < faces.size(); ++i) faces[i] = i;
  return Sample(mesh, faces, options);
}

LabelledCloud SampleSite(const Site& site, const MeshSamplingOptions& options) {
  options.Check();
  const SiteMesh& mesh = site.mesh;
  const Eigen::Vector3d lo = site.bounds_min.array() - options.crop_margin;
  const Eigen::Vector3d hi = site.bounds_max.array() + options.crop_margin;
  constexpr double kOnPlane = 1e-3;
  std::vector<std::size_t> faces;
  for (std::size_t i = 0; i < mesh.faces.size(); ++i) {
    const Eigen::Vector3i& f = mesh.faces[i];
    const Eigen::Vector3d a = mesh.vertices[f[0]].cast<double>(), b = mesh.vertices[f[1]].cast<double>(),
                          c = mesh.vertices[f[2]].cast<double>();
    const Eigen::Vector3d fmin = a.cwiseMin(b).cwiseMin(c), fmax = a.cwiseMax(b).cwiseMax(c);
    if ((fmax.array() < lo.array()).any() || (fmin.array() > hi.array()).any()) continue;
    const Eigen::Vector3d normal = (b - a).cross(c - a).normalized();
    bool faces_out = false;
    for (int axis = 0; axis < 3; ++axis) {
      const bool flat = fmax[axis] - fmin[axis] < kOnPlane;
      faces_out = faces_out || (flat && std::abs(fmin[axis] - site.bounds_min[axis]) < kOnPlane && normal[axis] < -0.99) ||
                  (flat && std::abs(fmax[axis] - site.bounds_max[axis]) < kOnPlane && normal[axis] > 0.99);
    }
    if (!faces_out) faces.push_back(i);
  }
  LabelledCloud cloud = Sample(mesh, faces, options);
  // Faces straddling the box (walls reaching into the slabs) may still put a few points outside.
  LabelledCloud kept;
  for (std::size_t k = 0; k < cloud.size(); ++k) {
    const Eigen::Vector3d p = cloud.points[k].cast<double>();
    if ((p.array() < lo.array()).any() || (p.array() > hi.array()).any()) continue;
    kept.points.push_back(cloud.points[k]);
    kept.label.push_back(cloud.label[k]);
    kept.instance.push_back(cloud.instance[k]);
  }
  return kept;
}

}  // namespace mavis
