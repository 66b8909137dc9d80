#include "capture/rig.h"

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {

nlohmann::json PoseToJson(const Rigid3d& p) {
  return {{"qw", p.rotation.w()},    {"qx", p.rotation.x()},    {"qy", p.rotation.y()},   {"qz", p.rotation.z()},
          {"tx", p.translation.x()}, {"ty", p.translation.y()}, {"tz", p.translation.z()}};
}

Rigid3d PoseFromJson(const nlohmann::json& rig, const char* key, const std::string& where) {
  MAVIS_CHECK_INPUT(rig.contains(key) && rig[key].is_object(), "{}: no '{}' pose", where, key);
  const nlohmann::json& j = rig[key];
  for (const char* k : {"qw", "qx", "qy", "qz", "tx", "ty", "tz"})
    MAVIS_CHECK_INPUT(j.contains(k) && j[k].is_number(), "{}: {} has no number '{}'", where, key, k);
  const Eigen::Quaterniond q(j["qw"].get<double>(), j["qx"].get<double>(), j["qy"].get<double>(), j["qz"].get<double>());
  MAVIS_CHECK_INPUT(q.norm() > 1e-9, "{}: {} has a zero quaternion", where, key);
  return {q.normalized(), Eigen::Vector3d(j["tx"].get<double>(), j["ty"].get<double>(), j["tz"].get<double>())};
}

}  // namespace

nlohmann::json RigToJson(const SensorRig& rig) {
  return {{"body_from_cam", PoseToJson(rig.body_from_cam)}, {"body_from_lidar", PoseToJson(rig.body_from_lidar)}};
}

std::optional<SensorRig> ReadRig(const std::filesystem::path& log_dir) {
  const std::filesystem::path path = log_dir / "rig.json";
  if (!std::filesystem::is_regular_file(path)) return std::nullopt;
  const nlohmann::json rig = nlohmann::json::parse(ReadTextFile(path), nullptr, false);
  MAVIS_CHECK_INPUT(rig.is_object(), "{}: not a JSON object", path.string());
  return SensorRig{PoseFromJson(rig, "body_from_cam", path.string()), PoseFromJson(rig, "body_from_lidar", path.string())};
}

}  // namespace mavis
