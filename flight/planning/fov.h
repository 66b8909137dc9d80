// Camera field of view and image footprint at a shooting distance (paper, Sec. III-B-1).
#pragma once

#include "core/camera.h"

namespace mavis {

// θx = 2·atan(cx/fx), θy = 2·atan(cy/fy), radians.
struct CameraFov {
  double theta_x = 0.0;
  double theta_y = 0.0;
};

CameraFov FovFromIntrinsics(const Camera& camera);

// The image footprint on a plane facing the camera at distance D:
// FOV_w = 2·D·tan(θx/2), FOV_h = 2·D·tan(θy/2), metres.
struct Footprint {
  double width = 0.0;
  double height = 0.0;
};

Footprint FootprintAt(const CameraFov& fov, double distance);

// The distance D at which one pixel covers `gsd_mm_per_px` millimetres: D = GSD·fx / 1000.
double ShootingDistanceForGsd(const Camera& camera, double gsd_mm_per_px);

}  // namespace mavis
