#include "recon/view_sets.h"

#include <cmath>
#include <limits>

#include <embree3/rtcore.h>

#include "core/error.h"
#include "core/parallel.h"

namespace mavis {

struct Occluder::Impl {
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

Occluder::Occluder() : impl_(std::make_unique<Impl>()) {
  impl_->device = rtcNewDevice(nullptr);
  if (!impl_->device) throw std::runtime_error("Embree: rtcNewDevice failed");
  impl_->scene = rtcNewScene(impl_->device);
}

Occluder::~Occluder() = default;

std::unique_ptr<Occluder> Occluder::FromMesh(const SiteMesh& mesh) {
  std::unique_ptr<Occluder> o(new Occluder());
  RTCGeometry geom = rtcNewGeometry(o->impl_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                        3 * sizeof(float), mesh.vertices.size()));
  for (std::size_t i = 0; i < mesh.vertices.size(); ++i) {
    for (int k = 0; k < 3; ++k) v[3 * i + k] = mesh.vertices[i][k];
  }
  auto* f = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                           3 * sizeof(unsigned), mesh.faces.size()));
  for (std::size_t i = 0; i < mesh.faces.size(); ++i) {
    for (int k = 0; k < 3; ++k) f[3 * i + k] = static_cast<unsigned>(mesh.faces[i][k]);
  }
  rtcCommitGeometry(geom);
  rtcAttachGeometry(o->impl_->scene, geom);
  rtcReleaseGeometry(geom);
  rtcCommitScene(o->impl_->scene);
  return o;
}

std::unique_ptr<Occluder> Occluder::FromPoints(const std::vector<Eigen::Vector3f>& points, float radius) {
  std::unique_ptr<Occluder> o(new Occluder());
  RTCGeometry geom = rtcNewGeometry(o->impl_->device, RTC_GEOMETRY_TYPE_SPHERE_POINT);
  auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4,
                                                        4 * sizeof(float), points.size()));
  for (std::size_t i = 0; i < points.size(); ++i) {
    for (int k = 0; k < 3; ++k) v[4 * i + k] = points[i][k];
    v[4 * i + 3] = radius;
  }
  rtcCommitGeometry(geom);
  rtcAttachGeometry(o->impl_->scene, geom);
  rtcReleaseGeometry(geom);
  rtcCommitScene(o->impl_->scene);
  return o;
}

bool Occluder::Visible(const Eigen::Vector3d& from, const Eigen::Vector3d& to, double margin) const {
  const Eigen::Vector3d d = to - from;
  const double length = d.norm();
  if (length <= margin) return true;
  const Eigen::Vector3d dir = d / length;
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRay ray{};
  ray.org_x = static_cast<float>(from.x());
  ray.org_y = static_cast<float>(from.y());
  ray.org_z = static_cast<float>(from.z());
  ray.dir_x = static_cast<float>(dir.x());
  ray.dir_y = static_cast<float>(dir.y());
  ray.dir_z = static_cast<float>(dir.z());
  ray.tnear = 0.0f;
  ray.tfar = static_cast<float>(length - margin);
  ray.mask = 0xFFFFFFFFu;
  rtcOccluded1(impl_->scene, &context, &ray);
  return ray.tfar >= 0.0f;  // Embree sets tfar to -inf on a hit
}

void ViewSetOptions::Check() const {
  MAVIS_CHECK_INPUT(test_every >= 2, "views.test_every: {} must be at least 2", test_every);
  MAVIS_CHECK_INPUT(surface_samples >= 6, "views.surface_samples: {} must be at least 6", surface_samples);
  MAVIS_CHECK_INPUT(min_visible_fraction > 0 && min_visible_fraction <= 1,
                    "views.min_visible_fraction: {} is not in (0, 1]", min_visible_fraction);
  MAVIS_CHECK_INPUT(occlusion_margin >= 0, "views.occlusion_margin: {} must not be negative", occlusion_margin);
  MAVIS_CHECK_INPUT(point_margin >= 0, "views.point_margin: {} must not be negative", point_margin);
}

namespace {

// Evenly spread points on the box's four sides and top (its bottom usually stands on the floor),
// each face getting samples in proportion to its area.
std::vector<Eigen::Vector3d> BoxSurfaceSamples(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, int n) {
  const Eigen::Vector3d s = (hi - lo).cwiseMax(1e-3);
  struct Face { int u, v, w; double at; };
  const Face faces[] = {{1, 2, 0, lo.x()}, {1, 2, 0, hi.x()}, {0, 2, 1, lo.y()}, {0, 2, 1, hi.y()}, {0, 1, 2, hi.z()}};
  double total = 0.0;
  for (const Face& f : faces) total += s[f.u] * s[f.v];
  std::vector<Eigen::Vector3d> out;
  for (const Face& f : faces) {
    const double share = n * s[f.u] * s[f.v] / total;
    const int nu = std::max(1, static_cast<int>(std::round(std::sqrt(share * s[f.u] / s[f.v]))));
    const int nv = std::max(1, static_cast<int>(std::round(share / nu)));
    for (int a = 0; a < nu; ++a) {
      for (int b = 0; b < nv; ++b) {
        Eigen::Vector3d p;
        p[f.u] = lo[f.u] + (a + 0.5) / nu * s[f.u];
        p[f.v] = lo[f.v] + (b + 0.5) / nv * s[f.v];
        p[f.w] = f.at;
        out.push_back(p);
      }
    }
  }
  return out;
}

// Every test_every-th frame that sees the instance enough is held out, the others train.
void SplitViews(const ViewSetOptions& o, InstanceViews* views) {
  int k = 0;
  for (std::size_t i = 0; i < views->visible_fraction.size(); ++i) {
    if (views->visible_fraction[i] < o.min_visible_fraction) continue;
    (k++ % o.test_every == o.test_every - 1 ? views->test : views->train).push_back(static_cast<int>(i));
  }
}

}  // namespace

InstanceViews SelectInstanceViews(const ViewSetOptions& o, const Reconstruction& rec, const SiteInstance& instance,
                                  const Occluder* occluder) {
  o.Check();
  InstanceViews views;
  views.instance = instance.id;
  const std::vector<Eigen::Vector3d> samples = BoxSurfaceSamples(instance.bbox_min, instance.bbox_max, o.surface_samples);
  views.visible_fraction.assign(rec.images.size(), 0.0);
  ParallelFor(rec.images.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const Rigid3d& cam_from_world = rec.images[i].cam_from_world;
      const Eigen::Vector3d centre = cam_from_world.Inverse().translation;
      int seen = 0;
      for (const Eigen::Vector3d& x : samples) {
        // A side facing away from the camera is hidden by the instance itself.
        const Eigen::Vector3d to_cam = centre - x;
        bool faces = false;
        for (int k = 0; k < 3; ++k) {
          faces |= (std::abs(x[k] - instance.bbox_min[k]) < 1e-9 && to_cam[k] < 0) ||
                   (std::abs(x[k] - instance.bbox_max[k]) < 1e-9 && to_cam[k] > 0);
        }
        if (!faces) continue;
        const Eigen::Vector3d p = cam_from_world * x;
        if (p.z() <= 0.05) continue;
        const Eigen::Vector2d px = rec.camera.ImgFromCam(p);
        if (px.x() < 0 || px.y() < 0 || px.x() >= rec.camera.width || px.y() >= rec.camera.height) continue;
        if (occluder && !occluder->Visible(centre, x, o.occlusion_margin)) continue;
        ++seen;
      }
      views.visible_fraction[i] = static_cast<double>(seen) / static_cast<double>(samples.size());
    }
  }, 4);
  SplitViews(o, &views);
  return views;
}

InstanceViews SceneViews(const ViewSetOptions& o, const Reconstruction& rec, int instance) {
  o.Check();
  InstanceViews views;
  views.instance = instance;
  views.visible_fraction.assign(rec.images.size(), 1.0);
  SplitViews(o, &views);
  return views;
}

std::vector<Eigen::Vector3d> InstancePoints(const ViewSetOptions& o, const Reconstruction& rec,
                                            const std::vector<Eigen::Vector3f>& map_points,
                                            const SiteInstance& instance) {
  const Eigen::Vector3d lo = instance.bbox_min.array() - o.point_margin;
  const Eigen::Vector3d hi = instance.bbox_max.array() + o.point_margin;
  auto inside = [&](const Eigen::Vector3d& x) { return (x.array() >= lo.array()).all() && (x.array() <= hi.array()).all(); };
  std::vector<Eigen::Vector3d> out;
  for (const Point3D& p : rec.points) {
    if (p.triangulated && inside(p.xyz)) out.push_back(p.xyz);
  }
  for (const Eigen::Vector3f& m : map_points) {
    const Eigen::Vector3d x = m.cast<double>();
    if (inside(x)) out.push_back(x);
  }
  return out;
}

}  // namespace mavis
