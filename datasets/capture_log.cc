#include "datasets/capture_log.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>
#include <set>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/ply.h"
#include "datasets/json_fields.h"
#include "datasets/tum.h"

namespace mavis {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr char kFramesHeader[] = "id,timestamp,image,exposure,blur_px,instance";
constexpr char kImuHeader[] = "timestamp,ax,ay,az,gx,gy,gz";
// Frames and poses are matched by timestamp; both are written from the same double, so this
// only absorbs the rounding of hand-written or converted files.
constexpr double kPoseTimeTolerance = 1e-6;

// The lines of a CSV file (no quoting: our fields never contain commas), with 1-based numbers.
struct CsvRow {
  int line = 0;
  std::vector<std::string> fields;
};

std::vector<CsvRow> ReadCsv(const fs::path& path, const std::string& header) {
  const std::string text = ReadTextFile(path);
  std::vector<CsvRow> rows;
  std::size_t pos = 0;
  int line_no = 0;
  bool seen_header = false;
  while (pos < text.size()) {
    std::size_t eol = text.find('\n', pos);
    if (eol == std::string::npos) eol = text.size();
    std::string line = text.substr(pos, eol - pos);
    pos = eol + 1;
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    if (!seen_header) {
      MAVIS_CHECK_INPUT(line == header, "{}:{}: header must be '{}', got '{}'", path.string(), line_no, header, line);
      seen_header = true;
      continue;
    }
    CsvRow row{line_no, {}};
    std::size_t start = 0;
    while (true) {
      const std::size_t comma = line.find(',', start);
      row.fields.push_back(line.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
    rows.push_back(std::move(row));
  }
  MAVIS_CHECK_INPUT(seen_header, "{}: empty file, expected header '{}'", path.string(), header);
  return rows;
}

template <typename T>
T ParseField(const std::string& text, const fs::path& file, int line, const char* field) {
  T value{};
  const char* end = text.data() + text.size();
  auto r = std::from_chars(text.data(), end, value);
  MAVIS_CHECK_INPUT(r.ec == std::errc() && r.ptr == end && !text.empty(), "{}:{}: field '{}' = '{}' is not a{} number",
                    file.string(), line, field, text, std::is_integral_v<T> ? "n integer" : "");
  if constexpr (std::is_floating_point_v<T>) {
    MAVIS_CHECK_INPUT(std::isfinite(value), "{}:{}: field '{}' = {} must be finite", file.string(), line, field, value);
  }
  return value;
}

void CheckFieldCount(const CsvRow& row, std::size_t expected, const fs::path& file, const std::string& header) {
  MAVIS_CHECK_INPUT(row.fields.size() == expected, "{}:{}: expected {} fields ({}), got {}", file.string(), row.line,
                    expected, header, row.fields.size());
}

// Pose at `t` from poses sorted by time, or nullptr when none is within the tolerance.
const TimedPose* FindPose(const std::vector<TimedPose>& sorted, double t) {
  auto it = std::lower_bound(sorted.begin(), sorted.end(), t,
                             [](const TimedPose& p, double x) { return p.timestamp < x; });
  const TimedPose* best = nullptr;
  if (it != sorted.end()) best = &*it;
  if (it != sorted.begin() && (!best || t - std::prev(it)->timestamp < best->timestamp - t)) best = &*std::prev(it);
  return best && std::abs(best->timestamp - t) <= kPoseTimeTolerance ? best : nullptr;
}

std::vector<TimedPose> ReadSortedTum(const fs::path& path) {
  std::vector<TimedPose> poses = ReadTum(path);
  std::stable_sort(poses.begin(), poses.end(),
                   [](const TimedPose& a, const TimedPose& b) { return a.timestamp < b.timestamp; });
  return poses;
}

std::string FormatBlur(double blur) { return std::isnan(blur) ? std::string() : fmt::format("{}", blur); }

}  // namespace

json CameraToJson(const Camera& camera) {
  return {{"model", CameraModelName(camera.model)},
          {"width", camera.width},
          {"height", camera.height},
          {"params", camera.params}};
}

Camera CameraFromJson(const json& j, const std::string& where) {
  Camera camera;
  camera.model = [&] {
    try {
      return CameraModelFromName(JsonString(j, "model", where));
    } catch (const InputError& e) {
      ThrowInput("{}: key 'model': {}", where, e.what());
    }
  }();
  camera.width = JsonInt(j, "width", where);
  camera.height = JsonInt(j, "height", where);
  const json& params = JsonField(j, "params", where);
  MAVIS_CHECK_INPUT(params.is_array(), "{}: key 'params' must be an array of numbers", where);
  for (std::size_t i = 0; i < params.size(); ++i) {
    MAVIS_CHECK_INPUT(params[i].is_number(), "{}: params[{}] must be a number, got {}", where, i, params[i].dump());
    camera.params.push_back(params[i].get<double>());
  }
  camera.Check(where);
  return camera;
}

std::vector<SparsePoint> ReadSparsePoints(const fs::path& path) {
  const PlyData ply = ReadPly(path);
  const PlyElement& v = ply.Require("vertex");
  const std::vector<double> x = v.Get<double>("x"), y = v.Get<double>("y"), z = v.Get<double>("z");
  const bool colour = v.Has("red") && v.Has("green") && v.Has("blue");
  std::vector<std::uint8_t> rgb[3];
  if (colour) {
    rgb[0] = v.Get<std::uint8_t>("red");
    rgb[1] = v.Get<std::uint8_t>("green");
    rgb[2] = v.Get<std::uint8_t>("blue");
  }
  const std::vector<double> error = v.Has("error") ? v.Get<double>("error") : std::vector<double>(v.count, -1.0);
  std::vector<SparsePoint> points(v.count);
  for (std::size_t i = 0; i < v.count; ++i) {
    SparsePoint& p = points[i];
    p.xyz = {x[i], y[i], z[i]};
    MAVIS_CHECK_INPUT(p.xyz.allFinite(), "{}: vertex {} is not finite", path.string(), i);
    if (colour) p.rgb = {rgb[0][i], rgb[1][i], rgb[2][i]};
    p.error = error[i];
  }
  return points;
}

void WriteSparsePoints(const fs::path& path, const std::vector<SparsePoint>& points) {
  std::vector<double> coord[3], error;
  std::vector<std::uint8_t> rgb[3];
  for (std::size_t i = 0; i < points.size(); ++i) {
    const SparsePoint& p = points[i];
    MAVIS_CHECK_INPUT(p.xyz.allFinite(), "{}: sparse point {} is not finite", path.string(), i);
    for (int k = 0; k < 3; ++k) {
      coord[k].push_back(p.xyz[k]);
      rgb[k].push_back(p.rgb[k]);
    }
    error.push_back(p.error);
  }
  PlyData ply;
  PlyElement& v = ply.Add("vertex");
  v.Set("x", coord[0]);
  v.Set("y", coord[1]);
  v.Set("z", coord[2]);
  v.Set("red", rgb[0]);
  v.Set("green", rgb[1]);
  v.Set("blue", rgb[2]);
  v.Set("error", error);
  WritePly(path, ply);
}

fs::path FrameImagePath(const fs::path& dir, const CaptureFrame& frame) {
  return ResolveInside(dir, frame.image, fmt::format("frame {} image", frame.id));
}

CaptureLog ReadCaptureLog(const fs::path& dir) {
  MAVIS_CHECK_INPUT(fs::is_directory(dir), "{}: not a capture log folder", dir.string());
  CaptureLog log;

  const fs::path meta_path = dir / "capture.json";
  MAVIS_CHECK_INPUT(fs::is_regular_file(meta_path), "{}: missing capture.json, not a capture log", dir.string());
  const json meta = ReadJsonFile(meta_path);
  const std::string where = meta_path.string();
  const int version = JsonInt(meta, "version", where);
  MAVIS_CHECK_INPUT(version == kCaptureLogVersion, "{}: key 'version' = {}, this mavis reads version {}", where, version,
                    kCaptureLogVersion);
  log.camera = CameraFromJson(JsonField(meta, "camera", where), where + ": camera");
  log.frame_rate = JsonNumber(meta, "frame_rate", where);
  MAVIS_CHECK_INPUT(log.frame_rate > 0, "{}: key 'frame_rate' = {} must be positive", where, log.frame_rate);
  log.exposure = JsonNumber(meta, "exposure", where);
  MAVIS_CHECK_INPUT(log.exposure >= 0, "{}: key 'exposure' = {} must not be negative", where, log.exposure);
  log.source = JsonString(meta, "source", where);
  if (meta.contains("import")) {
    MAVIS_CHECK_INPUT(meta["import"].is_object(), "{}: key 'import' must be an object", where);
    log.provenance = meta["import"];
  }
  if (meta.contains("lidar")) {
    const json& lidar = meta["lidar"];
    MAVIS_CHECK_INPUT(lidar.is_array(), "{}: key 'lidar' must be an array of paths", where);
    for (std::size_t i = 0; i < lidar.size(); ++i) {
      MAVIS_CHECK_INPUT(lidar[i].is_string(), "{}: lidar[{}] must be a string, got {}", where, i, lidar[i].dump());
      const std::string rel = lidar[i].get<std::string>();
      const fs::path file = ResolveInside(dir, rel, fmt::format("{}: lidar[{}]", where, i));
      MAVIS_CHECK_INPUT(fs::is_regular_file(file), "{}: lidar[{}] '{}': no such file", where, i, rel);
      log.lidar.push_back(rel);
    }
  }

  const fs::path poses_path = dir / "poses.tum";
  MAVIS_CHECK_INPUT(fs::is_regular_file(poses_path), "{}: missing poses.tum", dir.string());
  const std::vector<TimedPose> poses = ReadSortedTum(poses_path);
  const fs::path gt_path = dir / "poses_gt.tum";
  const bool has_gt = fs::is_regular_file(gt_path);
  const std::vector<TimedPose> poses_gt = has_gt ? ReadSortedTum(gt_path) : std::vector<TimedPose>{};

  const fs::path frames_path = dir / "frames.csv";
  MAVIS_CHECK_INPUT(fs::is_regular_file(frames_path), "{}: missing frames.csv", dir.string());
  std::set<int> ids;
  // Each pose serves one frame: two frames on one pose would silently share it.
  std::map<const TimedPose*, std::pair<int, int>> frame_of_pose;  // pose -> (frame id, frames.csv line)
  auto match = [&](const std::vector<TimedPose>& sorted, const fs::path& file, const CaptureFrame& f, int line) {
    const TimedPose* pose = FindPose(sorted, f.timestamp);
    MAVIS_CHECK_INPUT(pose, "{}:{}: frame {} at timestamp {} has no pose in {}", frames_path.string(), line, f.id,
                      f.timestamp, file.string());
    const auto [other, unique] = frame_of_pose.emplace(pose, std::make_pair(f.id, line));
    MAVIS_CHECK_INPUT(unique, "{}:{}: frame {} at timestamp {} matches the pose at {} in {}, which frame {} (line {}) "
                      "already uses", frames_path.string(), line, f.id, f.timestamp, pose->timestamp, file.string(),
                      other->second.first, other->second.second);
    return pose->pose;
  };
  for (const CsvRow& row : ReadCsv(frames_path, kFramesHeader)) {
    CheckFieldCount(row, 6, frames_path, kFramesHeader);
    CaptureFrame f;
    f.id = ParseField<int>(row.fields[0], frames_path, row.line, "id");
    MAVIS_CHECK_INPUT(ids.insert(f.id).second, "{}:{}: field 'id' = {} appears twice", frames_path.string(), row.line,
                      f.id);
    f.timestamp = ParseField<double>(row.fields[1], frames_path, row.line, "timestamp");
    f.image = row.fields[2];
    const std::string image_where = fmt::format("{}:{}: field 'image'", frames_path.string(), row.line);
    const fs::path image = ResolveInside(dir, f.image, image_where);
    MAVIS_CHECK_INPUT(fs::is_regular_file(image), "{}: '{}': no such image file", image_where, f.image);
    f.exposure = ParseField<double>(row.fields[3], frames_path, row.line, "exposure");
    MAVIS_CHECK_INPUT(f.exposure >= 0, "{}:{}: field 'exposure' = {} must not be negative", frames_path.string(),
                      row.line, f.exposure);
    if (!row.fields[4].empty()) f.blur_px = ParseField<double>(row.fields[4], frames_path, row.line, "blur_px");
    f.instance = ParseField<int>(row.fields[5], frames_path, row.line, "instance");
    f.world_from_cam = match(poses, poses_path, f, row.line);
    if (has_gt) f.world_from_cam_gt = match(poses_gt, gt_path, f, row.line);
    log.frames.push_back(std::move(f));
  }

  const fs::path imu_path = dir / "imu.csv";
  if (fs::is_regular_file(imu_path)) {
    static const char* kNames[7] = {"timestamp", "ax", "ay", "az", "gx", "gy", "gz"};
    for (const CsvRow& row : ReadCsv(imu_path, kImuHeader)) {
      CheckFieldCount(row, 7, imu_path, kImuHeader);
      double v[7];
      for (int k = 0; k < 7; ++k) v[k] = ParseField<double>(row.fields[k], imu_path, row.line, kNames[k]);
      log.imu.push_back({v[0], {v[1], v[2], v[3]}, {v[4], v[5], v[6]}});
    }
  }
  if (fs::is_regular_file(dir / "sparse.ply")) log.sparse_points = ReadSparsePoints(dir / "sparse.ply");
  return log;
}

struct CaptureLogWriter::Impl {
  explicit Impl(fs::path dir) : staging(std::move(dir)) {}
  StagingDir staging;
  std::vector<CaptureFrame> frames;
  std::set<int> ids;
  std::map<double, int> frame_at_time;  // poses.tum is matched to frames by time
  bool finished = false;
};

CaptureLogWriter::CaptureLogWriter(fs::path dir) : impl_(std::make_unique<Impl>(std::move(dir))) {}
CaptureLogWriter::~CaptureLogWriter() = default;

const fs::path& CaptureLogWriter::staging_dir() const { return impl_->staging.path(); }

void CaptureLogWriter::AddFrame(CaptureFrame frame, const cv::Mat& image) {
  MAVIS_CHECK_INPUT(!impl_->finished, "capture log: AddFrame after Finish");
  MAVIS_CHECK_INPUT(impl_->ids.insert(frame.id).second, "capture log: frame id {} added twice", frame.id);
  MAVIS_CHECK_INPUT(std::isfinite(frame.timestamp), "capture log: frame {} timestamp {} is not finite", frame.id,
                    frame.timestamp);
  const auto [other, unique] = impl_->frame_at_time.emplace(frame.timestamp, frame.id);
  MAVIS_CHECK_INPUT(unique, "capture log: frame {} has timestamp {}, as frame {} has; each frame needs its own time",
                    frame.id, frame.timestamp, other->second);
  MAVIS_CHECK_INPUT(frame.world_from_cam.IsFinite(), "capture log: frame {} pose is not finite", frame.id);
  MAVIS_CHECK_INPUT(!frame.world_from_cam_gt || frame.world_from_cam_gt->IsFinite(),
                    "capture log: frame {} ground-truth pose is not finite", frame.id);
  if (frame.image.empty()) frame.image = fmt::format("frames/{:06d}.png", frame.id);
  MAVIS_CHECK_INPUT(frame.image.find_first_of(",\n\r") == std::string::npos,
                    "capture log: frame {} image path '{}' must not contain a comma or newline", frame.id, frame.image);
  const fs::path path = FrameImagePath(staging_dir(), frame);
  if (image.empty()) {
    MAVIS_CHECK_INPUT(fs::is_regular_file(path), "capture log: frame {} has no image and {} was not written", frame.id,
                      frame.image);
  } else {
    WriteImage(path, image);
  }
  impl_->frames.push_back(std::move(frame));
}

void CaptureLogWriter::Finish(CaptureLog metadata) {
  MAVIS_CHECK_INPUT(!impl_->finished, "capture log: Finish called twice");
  const fs::path& dir = staging_dir();
  metadata.camera.Check("capture log camera");
  if (metadata.lidar.empty() && fs::is_directory(dir / "lidar")) {
    for (const auto& entry : fs::directory_iterator(dir / "lidar")) {
      if (entry.is_regular_file()) metadata.lidar.push_back(fs::relative(entry.path(), dir).generic_string());
    }
    std::sort(metadata.lidar.begin(), metadata.lidar.end());
  }

  json meta = {{"format", "mavis capture log"},
               {"version", kCaptureLogVersion},
               {"source", metadata.source},
               {"camera", CameraToJson(metadata.camera)},
               {"frame_rate", metadata.frame_rate},
               {"exposure", metadata.exposure}};
  if (!metadata.lidar.empty()) meta["lidar"] = metadata.lidar;
  if (!metadata.provenance.empty()) meta["import"] = metadata.provenance;
  WriteFileAtomic(dir / "capture.json", meta.dump(2) + "\n");

  std::string csv = std::string(kFramesHeader) + "\n";
  std::vector<TimedPose> poses, poses_gt;
  std::size_t with_gt = 0;
  for (const CaptureFrame& f : impl_->frames) {
    fmt::format_to(std::back_inserter(csv), "{},{},{},{},{},{}\n", f.id, f.timestamp, f.image, f.exposure,
                   FormatBlur(f.blur_px), f.instance);
    poses.push_back({f.timestamp, f.world_from_cam});
    if (f.world_from_cam_gt) {
      poses_gt.push_back({f.timestamp, *f.world_from_cam_gt});
      ++with_gt;
    }
  }
  MAVIS_CHECK_INPUT(with_gt == 0 || with_gt == impl_->frames.size(),
                    "capture log: {} of {} frames have a ground-truth pose; give all or none", with_gt,
                    impl_->frames.size());
  WriteFileAtomic(dir / "frames.csv", csv);
  WriteTum(dir / "poses.tum", poses);
  if (with_gt) WriteTum(dir / "poses_gt.tum", poses_gt);
  if (!metadata.imu.empty()) {
    std::string imu = std::string(kImuHeader) + "\n";
    for (const ImuSample& s : metadata.imu) {
      fmt::format_to(std::back_inserter(imu), "{},{},{},{},{},{},{}\n", s.timestamp, s.accel.x(), s.accel.y(),
                     s.accel.z(), s.gyro.x(), s.gyro.y(), s.gyro.z());
    }
    WriteFileAtomic(dir / "imu.csv", imu);
  }
  if (!metadata.sparse_points.empty()) WriteSparsePoints(dir / "sparse.ply", metadata.sparse_points);
  // What we wrote must read back; checking before the rename keeps a bad log from appearing.
  ReadCaptureLog(dir);
  impl_->staging.Commit();
  impl_->finished = true;
}

}  // namespace mavis
