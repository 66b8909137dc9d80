#include "splatting/data.h"

#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <unordered_map>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "capture/lidar.h"
#include "capture/rig.h"
#include "capture/trajectory.h"
#include "core/error.h"
#include "core/fs.h"
#include "core/hash.h"
#include "core/image.h"
#include "core/ply.h"
#include "core/voxel.h"
#include "datasets/capture_log.h"
#include "datasets/colmap.h"
#include "datasets/nerfstudio.h"

namespace mavis {
namespace {

constexpr char kImageMagic[8] = {'M', 'V', 'S', 'P', 'I', 'M', 'G', '1'};

struct Source {
  std::string name;
  std::filesystem::path image;
  Camera camera;  // as recorded, maybe distorted
  Rigid3d cam_from_world;
  // Capture log with --instance: the simulator's ground-truth instance image (gt/, ids stored
  // as id + 1) gives the mask when masks/ has none.
  std::filesystem::path gt_instance;
  int gt_id = 0;
};

// The pinhole camera the rasteriser sees: same focal length and principal point, scaled.
RasterCamera PinholeOf(const Camera& camera, const Rigid3d& cam_from_world, int downscale) {
  RasterCamera r;
  r.width = camera.width / downscale, r.height = camera.height / downscale;
  const double sx = double(r.width) / camera.width, sy = double(r.height) / camera.height;
  r.fx = camera.fx() * sx, r.fy = camera.fy() * sy;
  r.cx = (camera.cx() + 0.5) * sx - 0.5, r.cy = (camera.cy() + 0.5) * sy - 0.5;
  r.cam_from_world = cam_from_world;
  return r;
}

// Decodes, undistorts and downscales one image to planar float RGB in [0, 1].
void DecodeImage(const Source& s, const RasterCamera& target, std::vector<float>* out) {
  cv::Mat raw = ReadImage(s.image);
  MAVIS_CHECK_INPUT(raw.cols == s.camera.width && raw.rows == s.camera.height,
                    "{}: image is {}x{} but its camera is {}x{}", s.image.string(), raw.cols, raw.rows, s.camera.width, s.camera.height);
  cv::Mat rgb;
  const double scale = raw.depth() == CV_16U ? 1.0 / 65535.0 : (raw.depth() == CV_8U ? 1.0 / 255.0 : 1.0);
  if (raw.channels() == 1) cv::cvtColor(raw, rgb, cv::COLOR_GRAY2RGB);
  else if (raw.channels() == 4) cv::cvtColor(raw, rgb, cv::COLOR_BGRA2RGB);
  else cv::cvtColor(raw, rgb, cv::COLOR_BGR2RGB);
  rgb.convertTo(rgb, CV_32FC3, scale);
  if (s.camera.HasDistortion()) {
    // Each pinhole pixel samples the recorded image where the camera model puts its ray.
    cv::Mat map_x(s.camera.height, s.camera.width, CV_32F), map_y(s.camera.height, s.camera.width, CV_32F);
    for (int y = 0; y < s.camera.height; ++y)
      for (int x = 0; x < s.camera.width; ++x) {
        const Eigen::Vector3d ray((x - s.camera.cx()) / s.camera.fx(), (y - s.camera.cy()) / s.camera.fy(), 1.0);
        const Eigen::Vector2d px = s.camera.ImgFromCam(ray);
        map_x.at<float>(y, x) = float(px.x()), map_y.at<float>(y, x) = float(px.y());
      }
    cv::Mat undistorted;
    cv::remap(rgb, undistorted, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    rgb = undistorted;
  }
  if (rgb.cols != target.width || rgb.rows != target.height) {
    cv::Mat small;
    cv::resize(rgb, small, cv::Size(target.width, target.height), 0, 0, cv::INTER_AREA);
    rgb = small;
  }
  const std::size_t hw = std::size_t(target.width) * target.height;
  out->resize(3 * hw);
  for (int y = 0; y < target.height; ++y) {
    const cv::Vec3f* row = rgb.ptr<cv::Vec3f>(y);
    for (int x = 0; x < target.width; ++x)
      for (int c = 0; c < 3; ++c) (*out)[c * hw + std::size_t(y) * target.width + x] = std::clamp(row[x][c], 0.0f, 1.0f);
  }
}

// Cache key: the image file (path, size, time) and everything that shapes the decoded pixels.
std::filesystem::path CachePath(const std::filesystem::path& dir, const Source& s, const RasterCamera& target) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(s.image, ec);
  const auto time = std::filesystem::last_write_time(s.image, ec).time_since_epoch().count();
  std::string key = fmt::format("{}|{}|{}|{}x{}|{}", std::filesystem::absolute(s.image).string(), size, time, target.width,
                                target.height, CameraModelName(s.camera.model));
  for (double p : s.camera.params) key += fmt::format("|{:.17g}", p);
  return dir / (Sha256Hex(key).substr(0, 32) + ".f32");
}

bool ReadCached(const std::filesystem::path& path, const RasterCamera& target, std::vector<float>* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  char magic[8];
  std::int32_t wh[2];
  in.read(magic, 8);
  in.read(reinterpret_cast<char*>(wh), sizeof(wh));
  if (!in || std::memcmp(magic, kImageMagic, 8) != 0 || wh[0] != target.width || wh[1] != target.height) return false;
  out->resize(3 * std::size_t(target.width) * target.height);
  in.read(reinterpret_cast<char*>(out->data()), std::streamsize(out->size() * sizeof(float)));
  return bool(in);
}

void WriteCached(const std::filesystem::path& path, const RasterCamera& target, const std::vector<float>& image) {
  std::string bytes(kImageMagic, 8);
  const std::int32_t wh[2] = {target.width, target.height};
  bytes.append(reinterpret_cast<const char*>(wh), sizeof(wh));
  bytes.append(reinterpret_cast<const char*>(image.data()), image.size() * sizeof(float));
  WriteFileAtomic(path, bytes);
}

TrainingView MakeView(const Source& s, const std::filesystem::path& data_dir, const SplatDataOptions& o) {
  TrainingView v;
  v.name = s.name;
  v.camera = PinholeOf(s.camera, s.cam_from_world, o.downscale);
  const RasterCamera target = v.camera;
  const std::filesystem::path cache = CachePath(o.cache_dir, s, target);
  v.load_image = [s, target, cache](std::vector<float>* out) {
    if (ReadCached(cache, target, out)) return;
    DecodeImage(s, target, out);
    WriteCached(cache, target, *out);
  };
  std::filesystem::path mask = data_dir / "masks" / (s.image.stem().string() + ".png");
  const bool from_gt = !std::filesystem::exists(mask) && !s.gt_instance.empty() && std::filesystem::exists(s.gt_instance);
  if (from_gt) mask = s.gt_instance;
  if (std::filesystem::exists(mask)) {
    const Camera camera = s.camera;
    const int gt_id = from_gt ? s.gt_id : -1;
    v.load_mask = [mask, target, camera, gt_id](std::vector<unsigned char>* out) {
      cv::Mat m = gt_id >= 0 ? cv::Mat(ReadImage(mask) == gt_id) : ReadImage(mask, 0 /* grayscale */);
      MAVIS_CHECK_INPUT(m.cols == camera.width && m.rows == camera.height, "{}: mask is {}x{}, image is {}x{}",
                        mask.string(), m.cols, m.rows, camera.width, camera.height);
      if (m.cols != target.width || m.rows != target.height) cv::resize(m, m, cv::Size(target.width, target.height), 0, 0, cv::INTER_NEAREST);
      out->resize(std::size_t(target.width) * target.height);
      for (int y = 0; y < target.height; ++y)
        for (int x = 0; x < target.width; ++x) (*out)[std::size_t(y) * target.width + x] = m.at<unsigned char>(y, x) != 0;
    };
  }
  return v;
}

std::string SanitisedName(const std::string& path) {
  std::string name = std::filesystem::path(path).stem().string();
  for (char& c : name)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_') c = '_';
  return name;
}

// Whether any view's camera sees `p` (in front of it, inside the image; occlusion unknown).
bool SeenByAView(const Eigen::Vector3d& p, const std::vector<TrainingView>& views) {
  for (const TrainingView& v : views) {
    const Eigen::Vector3d x = v.camera.cam_from_world * p;
    if (!(x.z() > v.camera.near)) continue;
    const double u = v.camera.fx * x.x() / x.z() + v.camera.cx, w = v.camera.fy * x.y() / x.z() + v.camera.cy;
    if (u >= -0.5 && u <= v.camera.width - 0.5 && w >= -0.5 && w <= v.camera.height - 0.5) return true;
  }
  return false;
}

// Initial points from a log's LiDAR scans: each point to the world through the log's camera poses
// (poses.tum, interpolated at the point's time) and rig.json (body_from_cam, body_from_lidar);
// up to 64 scans evenly spread over the flight, averaged per voxel (the voxel grown from 2 cm by
// 1.25 until at most `max_points` remain), keeping the voxels some view sees. Returns a description
// for the log, empty (and no points) when the log has no scans, no rig or nothing the views see.
std::string LidarPoints(const std::filesystem::path& dir, const CaptureLog& log, const std::vector<TrainingView>& views,
                        int max_points, TrainingData* data) {
  if (log.lidar.empty() || log.frames.empty() || views.empty()) return {};
  const std::optional<SensorRig> rig = ReadRig(dir);
  if (!rig) {
    spdlog::warn("splat: {} has {} LiDAR scans but no rig.json; not using them", dir.string(), log.lidar.size());
    return {};
  }
  const Rigid3d cam_from_lidar = rig->body_from_cam.Inverse() * rig->body_from_lidar;
  std::vector<const CaptureFrame*> frames;
  for (const CaptureFrame& f : log.frames) frames.push_back(&f);
  std::sort(frames.begin(), frames.end(), [](const CaptureFrame* a, const CaptureFrame* b) { return a->timestamp < b->timestamp; });
  std::vector<double> times;
  std::vector<Rigid3d> poses;
  for (const CaptureFrame* f : frames) times.push_back(f->timestamp), poses.push_back(f->world_from_cam);
  if (times.size() == 1) times.push_back(times[0] + 1), poses.push_back(poses[0]);  // a still camera
  const Trajectory world_from_lidar = Trajectory(times, poses).Transformed(cam_from_lidar);
  const std::size_t step = std::max<std::size_t>(1, (log.lidar.size() + 63) / 64);
  std::vector<Eigen::Vector3d> world;
  std::size_t scans = 0;
  for (std::size_t k = 0; k < log.lidar.size(); k += step, ++scans) {
    const LidarFrame scan = ReadLidarFrame(ResolveInside(dir, log.lidar[k], "capture.json lidar"));
    for (std::size_t i = 0; i < scan.size(); ++i) {
      const Eigen::Vector3d p = world_from_lidar.Sample(scan.times[i]) * scan.points[i].cast<double>();
      if (p.allFinite()) world.push_back(p);
    }
  }
  // Voxel centroids: the scans' density and noise (2 cm) averaged out.
  std::vector<Eigen::Vector3d> centroids;
  double voxel = 0.02;
  for (;; voxel *= 1.25) {
    std::unordered_map<std::uint64_t, std::pair<Eigen::Vector3d, int>> cells;
    for (const Eigen::Vector3d& p : world) {
      // Exact for 2^20 voxels each side of the origin (20 km at 2 cm); points beyond share the edge voxels.
      const double edge = double(kVoxelKeyBias);
      const Eigen::Array3d c = (p / voxel).array().floor().max(-edge).min(edge - 1);
      const std::uint64_t key = VoxelKey(std::int64_t(c[0]), std::int64_t(c[1]), std::int64_t(c[2]));
      auto& cell = cells.try_emplace(key, Eigen::Vector3d::Zero(), 0).first->second;
      cell.first += p, ++cell.second;
    }
    centroids.clear();
    for (const auto& [key, cell] : cells) {
      const Eigen::Vector3d c = cell.first / cell.second;
      if (SeenByAView(c, views)) centroids.push_back(c);
    }
    if (int(centroids.size()) <= max_points) break;
  }
  // The hash map's order is not the same everywhere: sort, so a seed gives the same model.
  std::sort(centroids.begin(), centroids.end(), [](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
    return std::lexicographical_compare(a.data(), a.data() + 3, b.data(), b.data() + 3);
  });
  if (centroids.empty()) return {};
  data->points.clear(), data->colors.clear();
  for (const Eigen::Vector3d& c : centroids) data->points.push_back(c.cast<float>());
  return fmt::format("{} LiDAR points ({} of {} scans, {:.1f} cm voxels, seen by the views)", data->points.size(), scans,
                     log.lidar.size(), voxel * 100);
}

}  // namespace

void SplatDataOptions::Check() const {
  MAVIS_CHECK_INPUT(!data.empty(), "splat data: --data is required");
  MAVIS_CHECK_INPUT(std::filesystem::exists(data), "splat data: --data '{}' does not exist", data.string());
  MAVIS_CHECK_INPUT(!cache_dir.empty(), "splat data: cache_dir is required");
  MAVIS_CHECK_INPUT(downscale >= 1 && downscale <= 64, "splat data: downscale must be 1..64, got {}", downscale);
  MAVIS_CHECK_INPUT(mask_instance >= -1, "splat data: mask_instance must be a site instance id or -1, got {}",
                    mask_instance);
  MAVIS_CHECK_INPUT(points.empty() || std::filesystem::exists(points), "splat data: points file '{}' does not exist", points.string());
  MAVIS_CHECK_INPUT(lidar_points >= 0, "splat data: lidar_points must not be negative, got {}", lidar_points);
}

void ReadInitPoints(const std::filesystem::path& path, int instance, TrainingData* data) {
  const PlyData ply = ReadPly(path);
  const PlyElement* v = ply.Find("vertex");
  MAVIS_CHECK_INPUT(v != nullptr, "{}: no 'vertex' element", path.string());
  const auto x = v->Get<float>("x"), y = v->Get<float>("y"), z = v->Get<float>("z");
  const bool rgb = v->Has("red") && v->Has("green") && v->Has("blue");
  std::vector<float> r, g, b;
  if (rgb) {
    const bool bytes = v->Require("red").type == PlyType::kUInt8;
    r = v->Get<float>("red"), g = v->Get<float>("green"), b = v->Get<float>("blue");
    const float s = bytes ? 1.0f / 255.0f : 1.0f;
    for (std::size_t i = 0; i < r.size(); ++i) r[i] *= s, g[i] *= s, b[i] *= s;
  }
  std::vector<std::int32_t> inst;
  if (instance >= 0 && v->Has("instance")) inst = v->Get<std::int32_t>("instance");
  data->points.clear(), data->colors.clear();
  for (std::size_t i = 0; i < x.size(); ++i) {
    if (!inst.empty() && inst[i] != instance) continue;
    const Eigen::Vector3f p(x[i], y[i], z[i]);
    MAVIS_CHECK_INPUT(p.allFinite(), "{}: vertex {} is not finite", path.string(), i);
    data->points.push_back(p);
    if (rgb) data->colors.push_back(Eigen::Vector3f(r[i], g[i], b[i]).cwiseMax(0.0f).cwiseMin(1.0f));
  }
  MAVIS_CHECK_INPUT(!data->points.empty(), "{}: no points{}", path.string(), instance >= 0 ? fmt::format(" of instance {}", instance) : "");
}

TrainingData LoadTrainingData(const SplatDataOptions& o) {
  o.Check();
  std::filesystem::create_directories(o.cache_dir);
  std::filesystem::path dir = o.data;
  std::vector<Source> sources;
  TrainingData data;
  std::optional<CaptureLog> capture_log;  // a capture log's own points initialise when nothing else does
  if (dir.extension() == ".json" && dir.filename() != "transforms.json") {
    // A view set of the refine stage (views/<instance>.json): refined poses and intrinsics of
    // the frames that see one instance, its train/test split, and its initialisation points.
    const nlohmann::json doc = nlohmann::json::parse(ReadTextFile(dir), nullptr, false);
    MAVIS_CHECK_INPUT(doc.is_object() && doc.contains("log") && doc.contains("train") && doc.contains("camera"),
                      "{}: not a view set (expected keys log, camera, train, test)", dir.string());
    try {
      const std::filesystem::path log_dir = doc["log"].get<std::string>();
      const CaptureLog log = ReadCaptureLog(log_dir);
      std::map<int, const CaptureFrame*> by_id;
      for (const CaptureFrame& f : log.frames) by_id[f.id] = &f;
      Camera camera;
      camera.model = CameraModelFromName(doc["camera"]["model"].get<std::string>());
      camera.width = doc["camera"]["width"].get<int>(), camera.height = doc["camera"]["height"].get<int>();
      camera.params = doc["camera"]["params"].get<std::vector<double>>();
      std::vector<std::pair<int, bool>> frames;  // frame id, held out
      std::map<int, Rigid3d> poses;
      for (const char* split : {"train", "test"}) {
        for (const nlohmann::json& v : doc.value(split, nlohmann::json::array())) {
          const int id = v["frame"].get<int>();
          MAVIS_CHECK_INPUT(by_id.count(id), "{}: frame {} is not in the log {}", dir.string(), id, log_dir.string());
          const std::vector<double> p = v["world_from_cam"].get<std::vector<double>>();
          MAVIS_CHECK_INPUT(p.size() == 7, "{}: frame {} world_from_cam needs 7 values", dir.string(), id);
          poses[id] = Rigid3d(Eigen::Quaterniond(p[6], p[3], p[4], p[5]), Eigen::Vector3d(p[0], p[1], p[2])).Inverse();
          frames.push_back({id, std::string(split) == "test"});
        }
      }
      std::sort(frames.begin(), frames.end());
      for (const auto& [id, held_out] : frames) {
        if (held_out) data.test.push_back(int(sources.size()));
        const CaptureFrame& f = *by_id[id];
        sources.push_back({SanitisedName(f.image), FrameImagePath(log_dir, f), camera, poses[id], {}, 0});
        if (o.mask_instance >= 0) {
          sources.back().gt_instance = log_dir / "gt" / fmt::format("{:06d}_instance.png", f.id);
          sources.back().gt_id = o.mask_instance + 1;
        }
      }
      if (o.points.empty() && doc.contains("points")) {
        const std::filesystem::path points = ResolveInside(dir.parent_path().parent_path(), doc["points"].get<std::string>(), dir.string());
        ReadInitPoints(points, -1, &data);
        data.points_source = fmt::format("{} points of the view set ({})", data.points.size(), points.string());
      }
      dir = log_dir;
    } catch (const nlohmann::json::exception& e) {
      ThrowInput("{}: {}", dir.string(), e.what());
    }
  } else if (std::filesystem::is_directory(dir) && std::filesystem::exists(dir / "capture.json")) {
    capture_log = ReadCaptureLog(dir);
    const CaptureLog& log = *capture_log;
    log.camera.Check(dir.string() + "/capture.json camera");
    for (const CaptureFrame& f : log.frames) {
      if (o.instance >= 0 && f.instance != o.instance) continue;
      Source src{SanitisedName(f.image), FrameImagePath(dir, f), log.camera, f.world_from_cam.Inverse(), {}, 0};
      if (o.instance >= 0) src.gt_instance = dir / "gt" / fmt::format("{:06d}_instance.png", f.id), src.gt_id = o.instance + 1;
      sources.push_back(src);
    }
  } else if (std::filesystem::is_regular_file(dir) || std::filesystem::exists(dir / "transforms.json")) {
    const std::filesystem::path file = std::filesystem::is_regular_file(dir) ? dir : dir / "transforms.json";
    dir = file.parent_path();
    const NerfstudioDataset ns = ReadNerfstudio(file);
    for (const NerfstudioFrame& f : ns.frames) {
      sources.push_back({SanitisedName(f.file_path), ResolveInside(dir, f.file_path, file.string()), f.camera, f.world_from_cam.Inverse(), {}, 0});
    }
    if (o.points.empty() && ns.json.contains("ply_file_path")) {
      ReadInitPoints(ResolveInside(dir, ns.json["ply_file_path"].get<std::string>(), file.string()), -1, &data);
      data.points_source = fmt::format("{} points of the dataset's ply_file_path", data.points.size());
    }
  } else {
    const ColmapModel model = ReadColmapModel(dir);  // throws listing where it looked
    const std::filesystem::path images = std::filesystem::exists(dir / "images") ? dir / "images" : dir;
    for (const ColmapImage& im : model.images) {
      const ColmapCamera* cam = model.FindCamera(im.camera_id);
      MAVIS_CHECK_INPUT(cam != nullptr, "{}: image '{}' has unknown camera {}", dir.string(), im.name, im.camera_id);
      sources.push_back({SanitisedName(im.name), ResolveInside(images, im.name, dir.string()), cam->camera, im.cam_from_world, {}, 0});
    }
    if (o.points.empty()) {
      for (const ColmapPoint3D& p : model.points) {
        data.points.push_back(p.xyz.cast<float>());
        data.colors.push_back(Eigen::Vector3f(p.rgb[0], p.rgb[1], p.rgb[2]) / 255.0f);
      }
      if (!data.points.empty()) data.points_source = fmt::format("{} COLMAP points3D", data.points.size());
    }
    std::sort(sources.begin(), sources.end(), [](const Source& a, const Source& b) { return a.image < b.image; });
  }
  if (!o.points.empty()) {
    ReadInitPoints(o.points, o.instance, &data);
    data.points_source = fmt::format("{} points of {}", data.points.size(), o.points.string());
  }
  std::set<std::string> names;
  for (Source& s : sources) {
    MAVIS_CHECK_INPUT(s.cam_from_world.IsFinite(), "{}: view '{}' has a non-finite pose", o.data.string(), s.name);
    s.camera.Check(o.data.string() + " view " + s.name);
    std::string name = s.name;
    for (int k = 2; !names.insert(name).second; ++k) name = fmt::format("{}_{}", s.name, k);
    s.name = name;
    data.views.push_back(MakeView(s, dir, o));
  }
  // A capture log without points given: what the log has, its LiDAR scans, else its sparse.ply.
  if (capture_log && data.points.empty() && o.lidar_points > 0) data.points_source = LidarPoints(dir, *capture_log, data.views, o.lidar_points, &data);
  if (capture_log && data.points.empty() && !capture_log->sparse_points.empty()) {
    for (const SparsePoint& p : capture_log->sparse_points) {
      data.points.push_back(p.xyz.cast<float>());
      data.colors.push_back(Eigen::Vector3f(p.rgb[0], p.rgb[1], p.rgb[2]) / 255.0f);
    }
    data.points_source = fmt::format("{} points of the log's sparse.ply", data.points.size());
  }
  spdlog::info("splat: {} views from {} at {}x{}; initial points: {}", data.views.size(), o.data.string(),
               data.views.empty() ? 0 : data.views[0].camera.width, data.views.empty() ? 0 : data.views[0].camera.height,
               data.points_source.empty() ? "none in the data" : data.points_source);
  return data;
}

}  // namespace mavis
