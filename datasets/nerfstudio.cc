#include "datasets/nerfstudio.h"

#include <cmath>
#include <optional>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <fmt/format.h>

#include "core/error.h"
#include "core/fs.h"
#include "datasets/exact_pose.h"
#include "datasets/json_fields.h"

namespace mavis {
namespace fs = std::filesystem;
using ojson = nlohmann::ordered_json;

namespace {

// OpenCV camera axes in OpenGL camera axes: y and z point the other way.
const Eigen::Matrix3d kFlipYZ = Eigen::Vector3d(1, -1, -1).asDiagonal();

const ojson* Lookup(const ojson& frame, const ojson& top, const char* key) {
  if (auto it = frame.find(key); it != frame.end()) return &*it;
  if (auto it = top.find(key); it != top.end()) return &*it;
  return nullptr;
}

Camera CameraOf(const ojson& frame, const ojson& top, const std::string& where) {
  auto need = [&](const char* key) -> const ojson& {
    const ojson* v = Lookup(frame, top, key);
    MAVIS_CHECK_INPUT(v, "{}: missing key '{}' (neither in the frame nor at the top level)", where, key);
    return *v;
  };
  auto number = [&](const char* key) { return JsonAsNumber(need(key), key, where); };
  auto optional = [&](const char* key) {
    const ojson* v = Lookup(frame, top, key);
    return v ? JsonAsNumber(*v, key, where) : 0.0;
  };
  std::string model = "OPENCV";
  if (const ojson* v = Lookup(frame, top, "camera_model")) {
    MAVIS_CHECK_INPUT(v->is_string(), "{}: key 'camera_model' must be a string, got {}", where, v->dump());
    model = v->get<std::string>();
  }
  const int w = JsonAsInt(need("w"), "w", where), h = JsonAsInt(need("h"), "h", where);
  const double fx = number("fl_x"), fy = number("fl_y"), cx = number("cx"), cy = number("cy");
  Camera camera;
  if (model == "PINHOLE") {
    camera = Camera::Pinhole(w, h, fx, fy, cx, cy);
  } else if (model == "OPENCV") {
    MAVIS_CHECK_INPUT(optional("k4") == 0.0, "{}: key 'k4' = {}: the r^8 radial term is not supported", where,
                      optional("k4"));
    camera = Camera::OpenCV(w, h, fx, fy, cx, cy, optional("k1"), optional("k2"), optional("p1"), optional("p2"),
                            optional("k3"));
  } else {
    ThrowInput("{}: key 'camera_model' = '{}' is not supported (OPENCV or PINHOLE)", where, model);
  }
  camera.Check(where);
  return camera;
}

// The intrinsics of a camera as nerfstudio keys; distortion keys that are zero are marked optional.
struct KeyValue {
  std::string key;
  ojson value;
  bool optional_zero = false;
};
std::vector<KeyValue> IntrinsicValues(const Camera& camera, const std::string& where) {
  const Distortion8 d = camera.distortion();
  MAVIS_CHECK_INPUT(d[5] == 0 && d[6] == 0 && d[7] == 0,
                    "{}: camera {} has rational distortion k4..k6, which nerfstudio cannot store", where,
                    CameraModelName(camera.model));
  const bool pinhole = camera.model == CameraModel::kPinhole || camera.model == CameraModel::kSimplePinhole;
  const double k[] = {d[0], d[1], d[4], 0.0, d[2], d[3]};  // k1 k2 k3 k4 p1 p2
  std::vector<KeyValue> out = {{"w", camera.width},   {"h", camera.height}, {"fl_x", camera.fx()},
                               {"fl_y", camera.fy()}, {"cx", camera.cx()},  {"cy", camera.cy()}};
  const char* names[] = {"k1", "k2", "k3", "k4", "p1", "p2"};
  for (int i = 0; i < 6; ++i) {
    // k3 and k4 are left out unless used; k1 k2 p1 p2 are written for every OPENCV camera.
    out.push_back({names[i], k[i], k[i] == 0.0 && (pinhole || i == 2 || i == 3)});
  }
  out.push_back({"camera_model", pinhole ? "PINHOLE" : "OPENCV"});
  return out;
}

bool SameValue(const ojson& a, const ojson& b) {
  if (a.is_number() && b.is_number()) return a.get<double>() == b.get<double>();
  return a == b;
}

// Sets obj[key] unless it already holds the same value, so untouched values keep their spelling.
void Set(ojson& obj, const std::string& key, const ojson& value) {
  auto it = obj.find(key);
  if (it != obj.end() && SameValue(*it, value)) return;
  obj[key] = value;
}

ojson MatrixJson(const Eigen::Matrix4d& m) {
  ojson rows = ojson::array();
  for (int r = 0; r < 4; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
  return rows;
}

std::optional<Eigen::Matrix4d> ParseMatrix(const ojson& v) {
  if (!v.is_array() || v.size() != 4) return std::nullopt;
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r) {
    if (!v[r].is_array() || v[r].size() != 4) return std::nullopt;
    for (int c = 0; c < 4; ++c) {
      if (!v[r][c].is_number()) return std::nullopt;
      m(r, c) = v[r][c].get<double>();
    }
  }
  return m;
}

}  // namespace

Eigen::Matrix4d TransformMatrixFromPose(const Rigid3d& world_from_cam) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = world_from_cam.rotation.toRotationMatrix() * kFlipYZ;
  m.topRightCorner<3, 1>() = world_from_cam.translation;
  return m;
}

Rigid3d PoseFromTransformMatrix(const Eigen::Matrix4d& m, const std::string& where) {
  MAVIS_CHECK_INPUT(m.allFinite(), "{}: transform_matrix is not finite", where);
  MAVIS_CHECK_INPUT((m.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() < 1e-6,
                    "{}: transform_matrix last row must be [0, 0, 0, 1]", where);
  const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
  const double orthogonality = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  MAVIS_CHECK_INPUT(orthogonality < 1e-5 && r.determinant() > 0,
                    "{}: transform_matrix rotation is not a rotation (|R^T R - I| = {:.3g}, det = {:.6g})", where,
                    orthogonality, r.determinant());
  Rigid3d pose;
  pose.translation = m.topRightCorner<3, 1>();
  // Rounded so that reading a matrix we wrote gives back the pose it came from, bit for bit.
  pose.rotation = RoundedRotation(Eigen::Quaterniond(r * kFlipYZ));
  return pose;
}

NerfstudioDataset ReadNerfstudio(const fs::path& path) {
  const fs::path file = fs::is_directory(path) ? path / "transforms.json" : path;
  MAVIS_CHECK_INPUT(fs::is_regular_file(file), "{}: no transforms.json", path.string());
  const std::string text = ReadTextFile(file);
  NerfstudioDataset ds;
  try {
    ds.json = ojson::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    ThrowInput("{}: not valid JSON at byte {} ({})", file.string(), e.byte, e.what());
  } catch (const nlohmann::json::exception& e) {  // e.g. a number out of range
    ThrowInput("{}: not valid JSON ({})", file.string(), e.what());
  }
  ds.trailing_newline = !text.empty() && text.back() == '\n';
  const std::string where = file.string();
  const ojson& frames = JsonField(ds.json, "frames", where);
  MAVIS_CHECK_INPUT(frames.is_array(), "{}: key 'frames' must be an array", where);
  const fs::path root = file.parent_path();
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const std::string at = fmt::format("{}: frames[{}]", where, i);
    NerfstudioFrame f;
    f.json = frames[i];
    f.file_path = JsonString(f.json, "file_path", at);
    ResolveInside(root, f.file_path, at + ": file_path");
    const std::optional<Eigen::Matrix4d> m = ParseMatrix(JsonField(f.json, "transform_matrix", at));
    MAVIS_CHECK_INPUT(m, "{}: key 'transform_matrix' must be 4 rows of 4 numbers", at);
    f.world_from_cam = PoseFromTransformMatrix(*m, at);
    f.camera = CameraOf(f.json, ds.json, at);
    ds.frames.push_back(std::move(f));
  }
  return ds;
}

std::string FormatNerfstudio(const NerfstudioDataset& ds) {
  ojson top = ds.json.is_object() ? ds.json : ojson::object();
  std::vector<ojson> frames;
  std::vector<std::vector<KeyValue>> values;
  for (std::size_t i = 0; i < ds.frames.size(); ++i) {
    const NerfstudioFrame& f = ds.frames[i];
    ojson j = f.json.is_object() ? f.json : ojson::object();
    Set(j, "file_path", f.file_path);
    auto it = j.find("transform_matrix");
    const Eigen::Matrix4d m = TransformMatrixFromPose(f.world_from_cam);
    const std::optional<Eigen::Matrix4d> old = it != j.end() ? ParseMatrix(*it) : std::nullopt;
    if (!old || (*old - m).cwiseAbs().maxCoeff() > 1e-9) j["transform_matrix"] = MatrixJson(m);
    frames.push_back(std::move(j));
    values.push_back(IntrinsicValues(f.camera, fmt::format("frames[{}]", i)));
  }
  if (!frames.empty()) {
    for (std::size_t k = 0; k < values[0].size(); ++k) {
      const std::string& key = values[0][k].key;
      bool shared = true, all_optional = true, present = top.contains(key);
      for (std::size_t i = 0; i < frames.size(); ++i) {
        shared = shared && SameValue(values[i][k].value, values[0][k].value);
        all_optional = all_optional && values[i][k].optional_zero;
        present = present || frames[i].contains(key);
      }
      if (all_optional && !present) continue;
      if (shared) {
        Set(top, key, values[0][k].value);
        for (std::size_t i = 0; i < frames.size(); ++i) {
          if (frames[i].contains(key)) Set(frames[i], key, values[0][k].value);
        }
      } else {
        top.erase(key);
        for (std::size_t i = 0; i < frames.size(); ++i) Set(frames[i], key, values[i][k].value);
      }
    }
  }
  top["frames"] = std::move(frames);
  // ensure_ascii and indent 4 match Python's json.dump(..., indent=4), which nerfstudio uses.
  return top.dump(4, ' ', true) + (ds.trailing_newline ? "\n" : "");
}

void WriteNerfstudio(const fs::path& path, const NerfstudioDataset& dataset) {
  WriteFileAtomic(fs::is_directory(path) ? path / "transforms.json" : path, FormatNerfstudio(dataset));
}

}  // namespace mavis
