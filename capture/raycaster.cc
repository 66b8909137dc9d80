#include "capture/raycaster.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include <embree3/rtcore.h>

#include "core/error.h"

namespace mavis {

struct SiteRaycaster::Impl {
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  std::vector<Eigen::Vector3f> clearance_directions;
};

SiteRaycaster::SiteRaycaster(const SiteMesh& mesh) : impl_(new Impl) {
  MAVIS_CHECK_INPUT(!mesh.faces.empty(), "raycaster: the site mesh has no faces");
  impl_->device = rtcNewDevice(nullptr);
  if (impl_->device == nullptr) throw std::runtime_error("Embree: rtcNewDevice failed");
  impl_->scene = rtcNewScene(impl_->device);
  rtcSetSceneBuildQuality(impl_->scene, RTC_BUILD_QUALITY_HIGH);
  RTCGeometry geometry = rtcNewGeometry(impl_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* vertices = static_cast<float*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                               3 * sizeof(float), mesh.vertices.size()));
  for (std::size_t i = 0; i < mesh.vertices.size(); ++i) {
    for (int c = 0; c < 3; ++c) vertices[3 * i + c] = mesh.vertices[i][c];
  }
  auto* indices = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                                3 * sizeof(unsigned), mesh.faces.size()));
  for (std::size_t i = 0; i < mesh.faces.size(); ++i) {
    for (int c = 0; c < 3; ++c) {
      MAVIS_CHECK_INPUT(mesh.faces[i][c] >= 0 && static_cast<std::size_t>(mesh.faces[i][c]) < mesh.vertices.size(),
                        "raycaster: face {} has vertex index {} out of range", i, mesh.faces[i][c]);
      indices[3 * i + c] = static_cast<unsigned>(mesh.faces[i][c]);
    }
  }
  rtcCommitGeometry(geometry);
  rtcAttachGeometry(impl_->scene, geometry);
  rtcReleaseGeometry(geometry);
  rtcCommitScene(impl_->scene);
  // Clearance probes: a Fibonacci sphere.
  constexpr int kDirections = 98;
  for (int i = 0; i < kDirections; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / kDirections;
    const double r = std::sqrt(1.0 - z * z), phi = i * M_PI * (3.0 - std::sqrt(5.0));
    impl_->clearance_directions.emplace_back(float(r * std::cos(phi)), float(r * std::sin(phi)), float(z));
  }
}

SiteRaycaster::~SiteRaycaster() {
  if (impl_->scene) rtcReleaseScene(impl_->scene);
  if (impl_->device) rtcReleaseDevice(impl_->device);
}

void SiteRaycaster::Intersect(std::size_t n, const Eigen::Vector3f* origins, const Eigen::Vector3f* directions,
                              float t_near, float t_far, float* distance, std::uint32_t* face) const {
  constexpr std::size_t kBatch = 256;
  alignas(64) RTCRayHit rays[kBatch];
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT;
  for (std::size_t begin = 0; begin < n; begin += kBatch) {
    const std::size_t m = std::min(kBatch, n - begin);
    for (std::size_t k = 0; k < m; ++k) {
      RTCRayHit& r = rays[k];
      const Eigen::Vector3f& o = origins[begin + k];
      const Eigen::Vector3f& d = directions[begin + k];
      r.ray.org_x = o.x(), r.ray.org_y = o.y(), r.ray.org_z = o.z();
      r.ray.dir_x = d.x(), r.ray.dir_y = d.y(), r.ray.dir_z = d.z();
      r.ray.tnear = t_near;
      r.ray.tfar = t_far;
      r.ray.time = 0.0f;
      r.ray.mask = 0xFFFFFFFFu;
      r.ray.id = static_cast<unsigned>(k);
      r.ray.flags = 0;
      r.hit.geomID = RTC_INVALID_GEOMETRY_ID;
      r.hit.primID = RTC_INVALID_GEOMETRY_ID;
    }
    rtcIntersect1M(impl_->scene, &context, rays, static_cast<unsigned>(m), sizeof(RTCRayHit));
    for (std::size_t k = 0; k < m; ++k) {
      const bool hit = rays[k].hit.geomID != RTC_INVALID_GEOMETRY_ID;
      distance[begin + k] = hit ? rays[k].ray.tfar : std::numeric_limits<float>::infinity();
      face[begin + k] = hit ? rays[k].hit.primID : kNoHit;
    }
  }
}

double SiteRaycaster::Clearance(const Eigen::Vector3d& point, double max_distance) const {
  const std::size_t n = impl_->clearance_directions.size();
  std::vector<Eigen::Vector3f> origins(n, point.cast<float>());
  std::vector<float> distance(n);
  std::vector<std::uint32_t> face(n);
  Intersect(n, origins.data(), impl_->clearance_directions.data(), 0.0f, float(max_distance), distance.data(),
            face.data());
  return std::min<double>(max_distance, *std::min_element(distance.begin(), distance.end()));
}

}  // namespace mavis
