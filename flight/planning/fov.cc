#include "flight/planning/fov.h"

#include <cmath>

#include "core/error.h"

namespace mavis {

CameraFov FovFromIntrinsics(const Camera& camera) {
  MAVIS_CHECK_INPUT(camera.fx() > 0 && camera.fy() > 0, "camera: focal lengths must be positive (fx {}, fy {})",
                    camera.fx(), camera.fy());
  return {2.0 * std::atan(camera.cx() / camera.fx()), 2.0 * std::atan(camera.cy() / camera.fy())};
}

Footprint FootprintAt(const CameraFov& fov, double distance) {
  return {2.0 * distance * std::tan(0.5 * fov.theta_x), 2.0 * distance * std::tan(0.5 * fov.theta_y)};
}

double ShootingDistanceForGsd(const Camera& camera, double gsd_mm_per_px) {
  MAVIS_CHECK_INPUT(gsd_mm_per_px > 0, "scan path: gsd_mm_per_px must be positive, got {}", gsd_mm_per_px);
  return gsd_mm_per_px * 1e-3 * camera.fx();
}

}  // namespace mavis
