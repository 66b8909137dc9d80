// Per-instance view sets for the splat stage: frames that see an instance (frustum plus an
// Embree occlusion test), split into training and held-out views, and initialisation points.
#pragma once

#include <nlohmann/json.hpp>

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "datasets/site.h"
#include "recon/reconstruction.h"

namespace mavis {

// Occlusion queries against a site mesh (triangles) or a prior map (points as small spheres).
class Occluder {
 public:
  static std::unique_ptr<Occluder> FromMesh(const SiteMesh& mesh);
  static std::unique_ptr<Occluder> FromPoints(const std::vector<Eigen::Vector3f>& points, float radius);
  ~Occluder();
  Occluder(const Occluder&) = delete;
  Occluder& operator=(const Occluder&) = delete;

  // True when nothing lies on the segment from `from` to within `margin` metres of `to`.
  bool Visible(const Eigen::Vector3d& from, const Eigen::Vector3d& to, double margin) const;

 private:
  Occluder();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct ViewSetOptions {
  int test_every = 8;                 // every 8th frame that sees the instance is held out
  int surface_samples = 400;          // points spread over the instance's bounding box
  double min_visible_fraction = 0.1;  // of the samples, in the frame and unoccluded
  double occlusion_margin = 0.08;     // m; hits this close to a sample count as the instance itself
  double point_margin = 0.15;         // m around the bounding box for initialisation points
  void Check() const;
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(ViewSetOptions, test_every, surface_samples, min_visible_fraction,
                                                occlusion_margin, point_margin)

struct InstanceViews {
  int instance = -1;
  std::vector<int> train, test;  // indices into Reconstruction::images, in flight order
  std::vector<double> visible_fraction;  // per image
};

// Frames of `reconstruction` (refined or at their prior) that see `instance`.
InstanceViews SelectInstanceViews(const ViewSetOptions& options, const Reconstruction& reconstruction,
                                  const SiteInstance& instance, const Occluder* occluder);

// The whole scene as the instance (a post-flight batch without instances): every frame sees it.
InstanceViews SceneViews(const ViewSetOptions& options, const Reconstruction& reconstruction, int instance);

// Triangulated points and map points within the instance's box (plus margin); colours are
// filled later from the images.
std::vector<Eigen::Vector3d> InstancePoints(const ViewSetOptions& options, const Reconstruction& reconstruction,
                                            const std::vector<Eigen::Vector3f>& map_points,
                                            const SiteInstance& instance);

}  // namespace mavis
