#include "datasets/site.h"

#include <cctype>
#include <cmath>
#include <map>
#include <set>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/ply.h"
#include "datasets/json_fields.h"

namespace mavis {
namespace fs = std::filesystem;
namespace {

constexpr int kSiteVersion = 1;
constexpr const char* kSiteMagic = "mavis-site";

struct LabelEntry {
  Label label;
  const char* name;
};
constexpr LabelEntry kLabels[] = {{Label::kOther, "other"},
                                  {Label::kGround, "ground"},
                                  {Label::kRoof, "roof"},
                                  {Label::kWall, "wall"},
                                  {Label::kColumn, "column"}};

Label LabelFromName(const std::string& name, const std::string& where) {
  for (const auto& e : kLabels) {
    if (name == e.name) return e.label;
  }
  ThrowInput("{}: key 'class': unknown class '{}' (expected column, wall, ground, roof or other)", where, name);
}

nlohmann::json Vec3ToJson(const Eigen::Vector3d& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); }

Eigen::Vector3d Vec3FromJson(const nlohmann::json& json, const char* key, const std::string& where) {
  const nlohmann::json& v = JsonField(json, key, where);
  MAVIS_CHECK_INPUT(v.is_array() && v.size() == 3, "{}: key '{}' must be an array of 3 numbers, got {}", where, key,
                    v.dump());
  Eigen::Vector3d out;
  for (int i = 0; i < 3; ++i) {
    MAVIS_CHECK_INPUT(v[i].is_number() && std::isfinite(v[i].get<double>()),
                      "{}: key '{}' must hold 3 finite numbers, got {}", where, key, v.dump());
    out[i] = v[i].get<double>();
  }
  return out;
}

// Material names become file names, so they are restricted to a safe alphabet.
bool IsSafeName(const std::string& name) {
  if (name.empty() || name.size() > 64) return false;
  for (unsigned char c : name) {
    if (!std::isalnum(c) && c != '_' && c != '-') return false;
  }
  return true;
}

bool IsPowerOfTwo(int n) { return n > 0 && (n & (n - 1)) == 0; }

void CheckMaterial(const Material& m, const std::string& where) {
  MAVIS_CHECK_INPUT(IsSafeName(m.name), "{}: material name '{}' must be 1-64 characters of [A-Za-z0-9_-]", where,
                    m.name);
  MAVIS_CHECK_INPUT(m.texture.type() == CV_8UC3 && m.texture.rows == m.texture.cols && IsPowerOfTwo(m.texture.rows),
                    "{}: material '{}' texture must be square, power-of-two, 8-bit BGR (got {}x{}, type {})", where,
                    m.name, m.texture.cols, m.texture.rows, m.texture.type());
  MAVIS_CHECK_INPUT(std::isfinite(m.metres_per_texture) && m.metres_per_texture > 0,
                    "{}: material '{}' key 'metres_per_texture' must be > 0, got {}", where, m.name,
                    m.metres_per_texture);
}

}  // namespace

std::string LabelName(Label label) {
  for (const auto& e : kLabels) {
    if (label == e.label) return e.name;
  }
  return "unknown";
}

nlohmann::json InstanceToJson(const SiteInstance& instance) {
  return {{"id", instance.id},
          {"class", LabelName(instance.label)},
          {"round", instance.round},
          {"centre", Vec3ToJson(instance.centre)},
          {"normal", Vec3ToJson(instance.normal)},
          {"yaw", instance.yaw},
          {"size", Vec3ToJson(instance.size)},
          {"bbox_min", Vec3ToJson(instance.bbox_min)},
          {"bbox_max", Vec3ToJson(instance.bbox_max)}};
}

SiteInstance InstanceFromJson(const nlohmann::json& json, const std::string& where) {
  SiteInstance out;
  out.id = JsonInt(json, "id", where);
  out.label = LabelFromName(JsonString(json, "class", where), where);
  const nlohmann::json& round = JsonField(json, "round", where);
  MAVIS_CHECK_INPUT(round.is_boolean(), "{}: key 'round' must be true or false, got {}", where, round.dump());
  out.round = round.get<bool>();
  out.centre = Vec3FromJson(json, "centre", where);
  out.normal = Vec3FromJson(json, "normal", where);
  out.yaw = JsonNumber(json, "yaw", where);
  out.size = Vec3FromJson(json, "size", where);
  out.bbox_min = Vec3FromJson(json, "bbox_min", where);
  out.bbox_max = Vec3FromJson(json, "bbox_max", where);
  MAVIS_CHECK_INPUT((out.size.array() >= 0).all(), "{}: key 'size' must not be negative, got {}", where,
                    JsonField(json, "size", where).dump());
  MAVIS_CHECK_INPUT((out.bbox_min.array() <= out.bbox_max.array()).all(),
                    "{}: key 'bbox_min' {} exceeds 'bbox_max' {}", where, JsonField(json, "bbox_min", where).dump(),
                    JsonField(json, "bbox_max", where).dump());
  return out;
}

void WriteSite(const fs::path& dir, const Site& site) {
  const SiteMesh& mesh = site.mesh;
  const std::size_t nv = mesh.vertices.size();
  const std::size_t nf = mesh.faces.size();
  MAVIS_CHECK_INPUT(mesh.uv.size() == nv, "WriteSite {}: {} uv for {} vertices", dir.string(), mesh.uv.size(), nv);
  MAVIS_CHECK_INPUT(mesh.face_label.size() == nf && mesh.face_instance.size() == nf && mesh.face_material.size() == nf,
                    "WriteSite {}: per-face arrays do not match {} faces", dir.string(), nf);
  std::set<std::string> names;
  for (const Material& m : site.materials) {
    CheckMaterial(m, "WriteSite " + dir.string());
    MAVIS_CHECK_INPUT(names.insert(m.name).second, "WriteSite {}: duplicate material '{}'", dir.string(), m.name);
  }

  StagingDir staging(dir);
  PlyData ply;
  ply.comments.push_back(fmt::format("{} mesh version {}", kSiteMagic, kSiteVersion));
  PlyElement& vertex = ply.Add("vertex");
  std::vector<float> x(nv), y(nv), z(nv), u(nv), v(nv);
  for (std::size_t i = 0; i < nv; ++i) {
    x[i] = mesh.vertices[i].x();
    y[i] = mesh.vertices[i].y();
    z[i] = mesh.vertices[i].z();
    u[i] = mesh.uv[i].x();
    v[i] = mesh.uv[i].y();
  }
  vertex.Set("x", x);
  vertex.Set("y", y);
  vertex.Set("z", z);
  vertex.Set("u", u);
  vertex.Set("v", v);
  PlyElement& face = ply.Add("face");
  std::vector<std::vector<std::int32_t>> indices(nf);
  for (std::size_t f = 0; f < nf; ++f) indices[f] = {mesh.faces[f][0], mesh.faces[f][1], mesh.faces[f][2]};
  face.SetList("vertex_indices", indices);
  face.Set("label", mesh.face_label);
  face.Set("instance", mesh.face_instance);
  face.Set("material", mesh.face_material);
  WritePly(staging.path() / "mesh.ply", ply);

  nlohmann::json json;
  json["format"] = kSiteMagic;
  json["version"] = kSiteVersion;
  json["preset"] = site.preset;
  json["seed"] = site.seed;
  json["bounds_min"] = Vec3ToJson(site.bounds_min);
  json["bounds_max"] = Vec3ToJson(site.bounds_max);
  json["materials"] = nlohmann::json::array();
  for (const Material& m : site.materials) {
    const std::string file = "materials/" + m.name + ".png";
    json["materials"].push_back({{"name", m.name}, {"file", file}, {"metres_per_texture", m.metres_per_texture}});
    WriteImage(staging.path() / file, m.texture);
  }
  json["instances"] = nlohmann::json::array();
  for (const SiteInstance& inst : site.instances) json["instances"].push_back(InstanceToJson(inst));
  if (!site.features.empty()) json["features"] = site.features;
  WriteFileAtomic(staging.path() / "site.json", json.dump(1) + "\n");
  staging.Commit();
}

Site ReadSite(const fs::path& dir) {
  MAVIS_CHECK_INPUT(fs::is_directory(dir), "{}: not a site folder (expected mesh.ply, site.json, materials/)",
                    dir.string());
  const fs::path json_path = dir / "site.json";
  const std::string where = json_path.string();
  const nlohmann::json json = ReadJsonFile(json_path);
  MAVIS_CHECK_INPUT(json.is_object(), "{}: expected a JSON object at the top level", where);
  MAVIS_CHECK_INPUT(json.value("format", "") == kSiteMagic, "{}: key 'format' must be '{}'", where, kSiteMagic);
  const int version = JsonInt(json, "version", where);
  MAVIS_CHECK_INPUT(version == kSiteVersion, "{}: key 'version' is {}, this build reads version {}", where, version,
                    kSiteVersion);

  Site site;
  site.preset = JsonString(json, "preset", where);
  site.seed = JsonInt(json, "seed", where);
  site.bounds_min = Vec3FromJson(json, "bounds_min", where);
  site.bounds_max = Vec3FromJson(json, "bounds_max", where);
  MAVIS_CHECK_INPUT((site.bounds_min.array() < site.bounds_max.array()).all(),
                    "{}: key 'bounds_min' must be below 'bounds_max' in x, y and z", where);

  const nlohmann::json& materials = JsonField(json, "materials", where);
  MAVIS_CHECK_INPUT(materials.is_array(), "{}: key 'materials' must be an array", where);
  std::set<std::string> names;
  for (std::size_t i = 0; i < materials.size(); ++i) {
    const std::string mwhere = fmt::format("{}: materials[{}]", where, i);
    Material m;
    m.name = JsonString(materials[i], "name", mwhere);
    const std::string file = JsonString(materials[i], "file", mwhere);
    m.metres_per_texture = JsonNumber(materials[i], "metres_per_texture", mwhere);
    MAVIS_CHECK_INPUT(names.insert(m.name).second, "{}: duplicate material name '{}'", mwhere, m.name);
    m.texture = ReadImage(ResolveInside(dir, file, mwhere + " key 'file'"), 1 /* cv::IMREAD_COLOR */);
    CheckMaterial(m, mwhere);
    site.materials.push_back(std::move(m));
  }

  const nlohmann::json& instances = JsonField(json, "instances", where);
  MAVIS_CHECK_INPUT(instances.is_array(), "{}: key 'instances' must be an array", where);
  std::map<int, Label> ids;  // id -> class
  for (std::size_t i = 0; i < instances.size(); ++i) {
    const std::string iwhere = fmt::format("{}: instances[{}]", where, i);
    SiteInstance inst = InstanceFromJson(instances[i], iwhere);
    MAVIS_CHECK_INPUT(inst.id >= 0, "{}: key 'id' must be >= 0, got {}", iwhere, inst.id);
    MAVIS_CHECK_INPUT(ids.emplace(inst.id, inst.label).second, "{}: duplicate instance id {}", iwhere, inst.id);
    site.instances.push_back(inst);
  }

  if (json.contains("features")) {
    MAVIS_CHECK_INPUT(json["features"].is_array(), "{}: key 'features' must be an array", where);
    site.features = json["features"];
  }

  const fs::path ply_path = dir / "mesh.ply";
  const std::string pwhere = ply_path.string();
  const PlyData ply = ReadPly(ply_path);
  const PlyElement& vertex = ply.Require("vertex");
  const PlyElement& face = ply.Require("face");
  const auto x = vertex.Get<float>("x"), y = vertex.Get<float>("y"), z = vertex.Get<float>("z");
  const auto u = vertex.Get<float>("u"), v = vertex.Get<float>("v");
  SiteMesh& mesh = site.mesh;
  mesh.vertices.resize(vertex.count);
  mesh.uv.resize(vertex.count);
  for (std::size_t i = 0; i < vertex.count; ++i) {
    mesh.vertices[i] = {x[i], y[i], z[i]};
    mesh.uv[i] = {u[i], v[i]};
    MAVIS_CHECK_INPUT(mesh.vertices[i].allFinite() && mesh.uv[i].allFinite(),
                      "{}: vertex {}: x y z u v must be finite", pwhere, i);
  }
  const auto indices = face.GetList<double>("vertex_indices");  // exact for any 32-bit index;
  const auto labels = face.Get<int>("label");
  mesh.face_instance = face.Get<std::int32_t>("instance");
  const auto material = face.Get<int>("material");
  mesh.faces.resize(face.count);
  mesh.face_label.resize(face.count);
  mesh.face_material.resize(face.count);
  for (std::size_t f = 0; f < face.count; ++f) {
    MAVIS_CHECK_INPUT(indices[f].size() == 3, "{}: face {} property 'vertex_indices' has {} corners, expected 3", pwhere,
                      f, indices[f].size());
    for (int k = 0; k < 3; ++k) {
      MAVIS_CHECK_INPUT(indices[f][k] >= 0 && indices[f][k] < static_cast<double>(vertex.count) &&
                            indices[f][k] == std::floor(indices[f][k]),
                        "{}: face {} property 'vertex_indices' refers to vertex {} of {}", pwhere, f, indices[f][k],
                        vertex.count);
      mesh.faces[f][k] = static_cast<int>(indices[f][k]);
    }
    MAVIS_CHECK_INPUT(labels[f] >= 0 && labels[f] <= static_cast<int>(Label::kColumn),
                      "{}: face {} property 'label' is {}, expected 0..4", pwhere, f, labels[f]);
    mesh.face_label[f] = static_cast<std::uint8_t>(labels[f]);
    const int id = mesh.face_instance[f];
    const auto inst = ids.find(id);
    MAVIS_CHECK_INPUT(id == -1 || inst != ids.end(),
                      "{}: face {} property 'instance' is {}, which site.json does not list", pwhere, f, id);
    MAVIS_CHECK_INPUT(id == -1 || static_cast<int>(inst->second) == labels[f],
                      "{}: face {} property 'label' is {} but its instance {} is a {}", pwhere, f, labels[f], id,
                      LabelName(inst->second));
    MAVIS_CHECK_INPUT(material[f] >= 0 && material[f] < static_cast<int>(site.materials.size()),
                      "{}: face {} property 'material' is {}, site.json lists {} materials", pwhere, f, material[f],
                      site.materials.size());
    mesh.face_material[f] = static_cast<std::uint16_t>(material[f]);
  }
  return site;
}

}  // namespace mavis
