// A synthetic building: labelled, textured triangle mesh plus its structural instances.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/rigid3.h"

namespace mavis {

// Point and face labels (DESIGN.md).
enum class Label : std::uint8_t { kOther = 0, kGround = 1, kRoof = 2, kWall = 3, kColumn = 4 };
std::string LabelName(Label label);

// A surface appearance: an 8-bit BGR texture tiled over `metres_per_texture` in world units.
struct Material {
  std::string name;
  cv::Mat texture;                 // BGR, CV_8UC3, square, power-of-two side
  double metres_per_texture = 1.0;
};

// Triangle mesh with one vertex set per face corner group; uv in texture repeats.
struct SiteMesh {
  std::vector<Eigen::Vector3f> vertices;
  // Per vertex, in texture repeats with image axes: u right, v down the image (texture row =
  // frac(v) * rows, row 0 = the PNG's top row), so uploading rows in order and sampling
  // (u, v) with GL_REPEAT is correct. Vertical faces: v = -z / metres_per_texture.
  std::vector<Eigen::Vector2f> uv;
  std::vector<Eigen::Vector3i> faces;
  std::vector<std::uint8_t> face_label;      // Label
  std::vector<std::int32_t> face_instance;   // -1 for none
  std::vector<std::uint16_t> face_material;  // index into Site::materials
};

// A structure the drone inspects. Columns: `centre` on the floor, `size` = (width x, depth y,
// height), `round` for circular sections (width = diameter). Walls: `centre` of the wall
// rectangle, `normal` pointing to the free side, `size` = (length, thickness, height).
struct SiteInstance {
  int id = -1;
  Label label = Label::kOther;
  bool round = false;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitX();
  double yaw = 0.0;                                   // rotation about z, radians
  Eigen::Vector3d size = Eigen::Vector3d::Zero();
  Eigen::Vector3d bbox_min = Eigen::Vector3d::Zero();  // axis-aligned bounds of its faces
  Eigen::Vector3d bbox_max = Eigen::Vector3d::Zero();
};

struct Site {
  std::string preset;
  int seed = 0;
  Eigen::Vector3d bounds_min = Eigen::Vector3d::Zero();  // the hall's inner box
  Eigen::Vector3d bounds_max = Eigen::Vector3d::Zero();
  SiteMesh mesh;
  std::vector<Material> materials;
  std::vector<SiteInstance> instances;
  // What the generator built, for tests and benchmarks to find each case (site.json
  // "features", optional): [{"kind": "window"|"door"|"partition"|"pilaster"|"platform"|...,
  // "instance": id or -1, "bbox_min", "bbox_max"}]. Free-form otherwise; never needed to fly.
  nlohmann::json features = nlohmann::json::array();
};

// The JSON form used in site.json and in the segment stage's instances.json:
// {"id", "class" ("column"|"wall"|"ground"|"roof"|"other"), "round", "centre", "normal", "yaw",
//  "size", "bbox_min", "bbox_max"}; reading throws InputError naming `where` and the field.
nlohmann::json InstanceToJson(const SiteInstance& instance);
SiteInstance InstanceFromJson(const nlohmann::json& json, const std::string& where);

// Site folder: mesh.ply (x y z u v; faces vertex_indices label instance material), site.json,
// materials/<name>.png. Reading validates and throws InputError naming the file and field.
void WriteSite(const std::filesystem::path& dir, const Site& site);
Site ReadSite(const std::filesystem::path& dir);

}  // namespace mavis
