#include "datasets/mesh_sampling.h"

#include <map>

#include <gtest/gtest.h>

#include "core/error.h"
#include "datasets/site_generator.h"

namespace mavis {
namespace {

Site SmallSite() {
  SiteOptions o;
  o.texture_size = 64;
  return GenerateSite(o);
}

TEST(MeshSampling, DensityLabelsAndInstancesFollowTheFaces) {
  const Site site = SmallSite();
  MeshSamplingOptions o;
  o.density = 200;
  const LabelledCloud cloud = SampleSite(site, o);
  ASSERT_EQ(cloud.label.size(), cloud.size());
  ASSERT_EQ(cloud.instance.size(), cloud.size());
  std::map<int, Label> label_of;
  for (const SiteInstance& i : site.instances) label_of[i.id] = i.label;
  std::map<int, int> per_instance;
  for (std::size_t k = 0; k < cloud.size(); ++k) {
    const Eigen::Vector3d p = cloud.points[k].cast<double>();
    ASSERT_TRUE((p.array() >= site.bounds_min.array() - 0.011).all() && (p.array() <= site.bounds_max.array() + 0.011).all())
        << p.transpose();
    if (cloud.instance[k] < 0) {
      EXPECT_EQ(cloud.label[k], static_cast<int>(Label::kOther));
      continue;
    }
    ASSERT_TRUE(label_of.count(cloud.instance[k]));
    EXPECT_EQ(cloud.label[k], static_cast<int>(label_of[cloud.instance[k]]));
    ++per_instance[cloud.instance[k]];
    // Column caps lie on the floor and the roof, out of sight: never sampled.
    if (cloud.label[k] == static_cast<int>(Label::kColumn)) {
      EXPECT_NE(cloud.points[k].z(), 0.0f);
      EXPECT_NE(cloud.points[k].z(), static_cast<float>(site.bounds_max.z()));
    }
  }
  // The floor of a 16 x 12 m bay at 200 points/m^2 (part of it under walls and clutter feet).
  EXPECT_NEAR(per_instance[kGroundInstance], 16 * 12 * 200, 0.03 * 16 * 12 * 200);
  // A column's four or round sides, 4 m tall.
  for (const SiteInstance& c : site.instances) {
    if (c.label != Label::kColumn) continue;
    const double perimeter = c.round ? M_PI * c.size.x() : 2 * (c.size.x() + c.size.y());
    const double expected = perimeter * c.size.z() * o.density;
    EXPECT_NEAR(per_instance[c.id], expected, 5 * std::sqrt(expected)) << c.id;
  }
}

TEST(MeshSampling, SeededAndUniformOnATriangle) {
  SiteMesh mesh;
  mesh.vertices = {{0, 0, 0}, {2, 0, 0}, {0, 2, 0}};
  mesh.uv.assign(3, Eigen::Vector2f::Zero());
  mesh.faces = {{0, 1, 2}};
  mesh.face_label = {4};
  mesh.face_instance = {101};
  mesh.face_material = {0};
  MeshSamplingOptions o;
  o.density = 20000;  // 40 000 points on 2 m^2
  const LabelledCloud a = SampleMesh(mesh, o), b = SampleMesh(mesh, o);
  ASSERT_EQ(a.size(), 40000u);
  EXPECT_EQ(a.points, b.points);
  // Uniform: the mean is the centroid and a quarter of the points fall in the corner triangle.
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  int corner = 0;
  for (const auto& p : a.points) {
    mean += p.cast<double>();
    corner += p.x() + p.y() < 1.0f;
    EXPECT_GE(p.x(), 0);
    EXPECT_GE(p.y(), 0);
    EXPECT_LE(p.x() + p.y(), 2.0001f);
  }
  mean /= a.size();
  EXPECT_NEAR(mean.x(), 2.0 / 3, 0.01);
  EXPECT_NEAR(mean.y(), 2.0 / 3, 0.01);
  EXPECT_NEAR(corner / 40000.0, 0.25, 0.01);
  o.seed = 2;
  EXPECT_NE(SampleMesh(mesh, o).points, a.points);
  o.density = -1;
  EXPECT_THROW(SampleMesh(mesh, o), InputError);
}

}  // namespace
}  // namespace mavis
