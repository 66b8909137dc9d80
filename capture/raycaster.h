// Embree BVH over a site mesh: batched ray casts returning hit distance and face.
#pragma once

#include <cstdint>
#include <limits>
#include <memory>

#include <Eigen/Core>

#include "datasets/site.h"

namespace mavis {

inline constexpr std::uint32_t kNoHit = std::numeric_limits<std::uint32_t>::max();

class SiteRaycaster {
 public:
  explicit SiteRaycaster(const SiteMesh& mesh);
  ~SiteRaycaster();
  SiteRaycaster(const SiteRaycaster&) = delete;
  SiteRaycaster& operator=(const SiteRaycaster&) = delete;

  // n rays (origin, unit direction), hits in [t_near, t_far]; writes distance (inf on a miss)
  // and face index (kNoHit on a miss). Thread-safe; callers parallelise over batches.
  void Intersect(std::size_t n, const Eigen::Vector3f* origins, const Eigen::Vector3f* directions, float t_near,
                 float t_far, float* distance, std::uint32_t* face) const;
  // Distance to the nearest surface along 98 directions (an upper bound on the true clearance,
  // tight to a few per cent), capped at `max_distance`.
  double Clearance(const Eigen::Vector3d& point, double max_distance) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mavis
