// The simulated drone's sensor rig: body frame x forward, y left, z up (FLU); the camera looks
// along body x (OpenCV axes: z forward, x right, y down); the IMU sits at the body origin.
#pragma once

#include <cmath>
#include <filesystem>
#include <optional>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "core/rigid3.h"

namespace mavis {

// body_from_cam for a forward camera pitched down by `pitch_down_deg`, mounted at `offset` in body.
inline Rigid3d BodyFromForwardCamera(double pitch_down_deg = 0.0,
                                     const Eigen::Vector3d& offset = Eigen::Vector3d(0.1, 0.0, 0.0)) {
  Eigen::Matrix3d r;  // columns: camera x, y, z axes expressed in body
  r.col(0) = -Eigen::Vector3d::UnitY();
  r.col(1) = -Eigen::Vector3d::UnitZ();
  r.col(2) = Eigen::Vector3d::UnitX();
  const Eigen::AngleAxisd pitch(pitch_down_deg * M_PI / 180.0, Eigen::Vector3d::UnitY());
  return {Eigen::Quaterniond(pitch * r), offset};
}

// body_from_lidar for a LiDAR on top of the body, rolled by `roll_deg` about body x (0: upright,
// its 360° scan in the horizontal plane; 90: scan plane vertical, seeing floor, roof and one side).
inline Rigid3d BodyFromLidar(double roll_deg = 0.0, const Eigen::Vector3d& offset = Eigen::Vector3d(0.0, 0.0, 0.08)) {
  return {Eigen::Quaterniond(Eigen::AngleAxisd(roll_deg * M_PI / 180.0, Eigen::Vector3d::UnitX())), offset};
}

// rig.json of a capture log: where the camera and the LiDAR sit in the body frame.
struct SensorRig {
  Rigid3d body_from_cam = BodyFromForwardCamera();
  Rigid3d body_from_lidar = BodyFromLidar();
};

// {"body_from_cam": {qw, qx, qy, qz, tx, ty, tz}, "body_from_lidar": {...}}.
nlohmann::json RigToJson(const SensorRig& rig);
// LOG/rig.json; nullopt when the log has none; InputError naming the file and key when it is
// not JSON or a pose lacks a number.
std::optional<SensorRig> ReadRig(const std::filesystem::path& log_dir);

}  // namespace mavis
