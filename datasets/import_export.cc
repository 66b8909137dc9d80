#include "datasets/import_export.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include <fmt/format.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/log.h"
#include "core/parallel.h"
#include "datasets/exact_pose.h"
#include "datasets/json_fields.h"
#include "datasets/tum.h"

namespace mavis {
namespace fs = std::filesystem;

void ImportOptions::Check() const {
  MAVIS_CHECK_INPUT(from == "colmap" || from == "nerfstudio" || from == "images",
                    "--from '{}': must be colmap, nerfstudio or images", from);
  MAVIS_CHECK_INPUT(fs::is_directory(in), "--in '{}': no such folder", in.string());
  MAVIS_CHECK_INPUT(std::isfinite(frame_rate) && frame_rate > 0, "--frame-rate {}: must be positive", frame_rate);
  MAVIS_CHECK_INPUT(images.empty() || fs::is_directory(images), "--images '{}': no such folder", images.string());
  MAVIS_CHECK_INPUT(poses.empty() || fs::is_regular_file(poses), "--poses '{}': no such file", poses.string());
  MAVIS_CHECK_INPUT(from == "images" || (poses.empty() && camera.empty()), "--poses and --camera apply to --from images");
  MAVIS_CHECK_INPUT(from == "colmap" || images.empty(), "--images applies to --from colmap");
  MAVIS_CHECK_INPUT(std::isfinite(perturb_m) && perturb_m >= 0, "--perturb: {} m must not be negative", perturb_m);
  MAVIS_CHECK_INPUT(std::isfinite(perturb_radius_fraction) && perturb_radius_fraction >= 0 && perturb_radius_fraction < 1,
                    "--perturb: {} % of the radius must be in [0, 100)", 100 * perturb_radius_fraction);
  MAVIS_CHECK_INPUT(perturb_m == 0 || perturb_radius_fraction == 0, "--perturb: give metres or a percentage, not both");
  MAVIS_CHECK_INPUT(std::isfinite(perturb_deg) && perturb_deg >= 0 && perturb_deg <= 180,
                    "--perturb: {} degrees must be in [0, 180]", perturb_deg);
}

void ExportOptions::Check() const {
  MAVIS_CHECK_INPUT(to == "colmap" || to == "nerfstudio", "--to '{}': must be colmap or nerfstudio", to);
}

namespace {

void CheckOutput(const fs::path& out, bool force) {
  MAVIS_CHECK_INPUT(!out.empty(), "--out: empty path");
  if (!fs::exists(out) || force) return;
  MAVIS_CHECK_INPUT(fs::is_directory(out) && fs::is_empty(out), "--out '{}': already exists (pass --force to replace it)",
                    out.string());
}

void PlaceFile(const fs::path& from, const fs::path& to, bool link) {
  fs::create_directories(to.parent_path());
  if (link) {
    // The real file: a hard link to a symbolic link would keep the link's target, which
    // may be relative to the source folder or outside the new one.
    std::error_code ec;
    fs::create_hard_link(fs::canonical(from), to, ec);
    if (!ec) return;  // other file systems: copy instead
  }
  fs::copy_file(from, to, fs::copy_options::overwrite_existing);
}

bool SameCamera(const Camera& a, const Camera& b) {
  return a.model == b.model && a.width == b.width && a.height == b.height && a.params == b.params;
}

// A capture log has one camera; every frame of the source must use the same intrinsics.
void RequireOneCamera(const Camera& first, const Camera& other, const std::string& where) {
  MAVIS_CHECK_INPUT(SameCamera(first, other),
                    "{}: intrinsics differ from the first frame's ({} {}x{} vs {} {}x{}); a capture log holds one camera",
                    where, CameraModelName(other.model), other.width, other.height, CameraModelName(first.model),
                    first.width, first.height);
}

}  // namespace

Rigid3d ColmapCamFromWorld(const Rigid3d& world_from_cam) {
  // The conjugate without renormalising, so the rotation converts back exactly.
  Rigid3d cam_from_world;
  cam_from_world.rotation = world_from_cam.rotation.conjugate();
  cam_from_world.translation = -(cam_from_world.rotation * world_from_cam.translation);
  return cam_from_world;
}

Rigid3d WorldFromColmapCam(const Rigid3d& cam_from_world) {
  Rigid3d world_from_cam;
  world_from_cam.rotation = KeepUnit(cam_from_world.rotation.conjugate());
  // Rounded to 1e-9 m so that the translation survives log -> COLMAP -> log exactly.
  world_from_cam.translation = RoundedTranslation(-(world_from_cam.rotation * cam_from_world.translation));
  return world_from_cam;
}

namespace {

struct PendingFrame {
  CaptureFrame frame;
  fs::path source;  // the image to copy to frame.image
  std::string name;  // the source's name for messages and ordering, as the dataset gives it
};

std::string SomeNames(const std::vector<std::string>& names, std::size_t shown = 8) {
  std::string out;
  for (std::size_t i = 0; i < std::min(shown, names.size()); ++i) out += (i ? ", " : "") + names[i];
  if (names.size() > shown) out += fmt::format(", ... ({} more)", names.size() - shown);
  return out;
}

// Frames whose image file is absent: a warning that lists them (they are left out), or with
// --strict an error.
void HandleMissing(const std::vector<std::string>& missing, std::size_t listed, const ImportOptions& o,
                   const std::string& where) {
  if (missing.empty()) return;
  MAVIS_CHECK_INPUT(!o.strict, "{}: {} of {} frames have no image file: {} (without --strict they are left out)",
                    where, missing.size(), listed, SomeNames(missing));
  MAVIS_CHECK_INPUT(missing.size() < listed, "{}: none of the {} frames has its image file ({})", where, listed,
                    SomeNames(missing));
  spdlog::warn("{}: {} of {} frames have no image file and are left out: {}", where, missing.size(), listed,
               SomeNames(missing));
}

// Radius of the camera positions: RMS distance from their centroid.
double CameraRadius(const std::vector<PendingFrame>& frames) {
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const PendingFrame& p : frames) centroid += p.frame.world_from_cam.translation;
  centroid /= static_cast<double>(frames.size());
  double sum = 0;
  for (const PendingFrame& p : frames) sum += (p.frame.world_from_cam.translation - centroid).squaredNorm();
  return std::sqrt(sum / static_cast<double>(frames.size()));
}

// Each pose moved by exactly `metres` and turned by exactly `degrees` about the camera centre,
// in seeded random directions; the source pose becomes the ground truth.
void Perturb(const ImportOptions& o, std::vector<PendingFrame>& frames, nlohmann::json* provenance) {
  if (o.perturb_m == 0 && o.perturb_radius_fraction == 0 && o.perturb_deg == 0) return;
  const double radius = CameraRadius(frames);
  const double metres = o.perturb_m > 0 ? o.perturb_m : o.perturb_radius_fraction * radius;
  std::mt19937_64 rng(o.seed);
  std::normal_distribution<double> normal;
  const auto direction = [&] {
    Eigen::Vector3d v;
    do v = Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
    while (v.norm() < 1e-6);
    return v.normalized();
  };
  for (PendingFrame& p : frames) {
    const Rigid3d truth = p.frame.world_from_cam;
    p.frame.world_from_cam_gt = truth;
    p.frame.world_from_cam.translation = truth.translation + metres * direction();
    const Eigen::AngleAxisd turn(o.perturb_deg * M_PI / 180.0, direction());
    p.frame.world_from_cam.rotation = (truth.rotation * Eigen::Quaterniond(turn)).normalized();
  }
  (*provenance)["perturbed"] = {{"metres", metres}, {"degrees", o.perturb_deg}, {"camera_radius", radius},
                                {"seed", o.seed}};
  spdlog::info("import: poses moved by {:.4g} (camera radius {:.4g}) and turned by {} deg; the source poses are "
               "poses_gt.tum",
               metres, radius, o.perturb_deg);
}

struct Decoded {
  int width = 0, height = 0;
  bool rewritten = false;
};

// The image as the log keeps it: 8-bit BGR with EXIF orientation applied, undistorted when asked.
// Copies the file when nothing changes, else writes frames/<stem>.png.
Decoded PlaceImage(PendingFrame& p, const Camera& camera, const Undistortion* undistortion, const fs::path& staging,
                   bool link) {
  const cv::Mat stored = ReadImageChecked(p.source);  // corrupt files stop here, with the codec's reason
  cv::Mat oriented;
  try {
    oriented = cv::imread(p.source.string(), cv::IMREAD_COLOR);  // EXIF orientation, 8-bit BGR
  } catch (const cv::Exception& e) {
    ThrowInput("{}: cannot decode image: OpenCV: {}", p.source.string(), e.err);
  }
  MAVIS_CHECK_INPUT(!oriented.empty(), "{}: not a readable image", p.source.string());
  Decoded d{oriented.cols, oriented.rows, false};
  if (d.width != camera.width || d.height != camera.height) return d;  // reported for all frames at once
  d.rewritten = undistortion != nullptr || stored.type() != CV_8UC3 || stored.size() != oriented.size() ||
                cv::norm(stored, oriented, cv::NORM_INF) != 0;
  if (!d.rewritten) {
    PlaceFile(p.source, FrameImagePath(staging, p.frame), link);
    return d;
  }
  p.frame.image = (fs::path(p.frame.image).replace_extension(".png")).generic_string();
  WriteImage(FrameImagePath(staging, p.frame), undistortion ? Undistort(*undistortion, oriented) : oriented);
  return d;
}

void WriteLog(const fs::path& out, CaptureLog meta, std::vector<PendingFrame> frames, const ImportOptions& o,
              nlohmann::json provenance) {
  MAVIS_CHECK_INPUT(!frames.empty(), "the dataset has no frames");
  Perturb(o, frames, &provenance);
  std::optional<Undistortion> undistortion;
  if (o.undistort && meta.camera.HasDistortion()) undistortion = MakeUndistortion(meta.camera);
  CaptureLogWriter writer(out);
  std::vector<Decoded> decoded(frames.size());
  {
    Progress progress("import", static_cast<std::int64_t>(frames.size()));
    ParallelFor(frames.size(), [&](std::size_t begin, std::size_t end) {
      for (std::size_t i = begin; i < end; ++i) {
        decoded[i] = PlaceImage(frames[i], meta.camera, undistortion ? &*undistortion : nullptr, writer.staging_dir(),
                                o.link_images);
        progress.Add();
      }
    });
    progress.Finish();
  }
  // One camera, one size: the images' sizes, with a few names each.
  std::map<std::pair<int, int>, std::vector<std::string>> by_size;
  for (std::size_t i = 0; i < frames.size(); ++i) by_size[{decoded[i].width, decoded[i].height}].push_back(frames[i].name);
  if (by_size.size() > 1) {
    std::string sizes;
    for (const auto& [size, names] : by_size)
      sizes += fmt::format("{}{}x{} ({} frame{}: {})", sizes.empty() ? "" : "; ", size.first, size.second,
                           names.size(), names.size() == 1 ? "" : "s", SomeNames(names, 3));
    ThrowInput("{}: the images have {} sizes, {}; a capture log holds one camera ({}x{})", o.in.string(),
               by_size.size(), sizes, meta.camera.width, meta.camera.height);
  }
  const auto [size, names] = *by_size.begin();
  MAVIS_CHECK_INPUT(size.first == meta.camera.width && size.second == meta.camera.height,
                    "{}: the images are {}x{} (after EXIF orientation) but the camera says {}x{}", o.in.string(),
                    size.first, size.second, meta.camera.width, meta.camera.height);
  std::set<std::string> targets;
  int rewritten = 0;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    MAVIS_CHECK_INPUT(targets.insert(frames[i].frame.image).second,
                      "{}: two frames would both be stored as {} (an image rewritten as PNG beside one of that name)",
                      o.in.string(), frames[i].frame.image);
    rewritten += decoded[i].rewritten;
  }
  provenance["order"] = "image file name, digit runs as numbers";
  provenance["rewritten_images"] = rewritten;
  if (undistortion) {
    provenance["undistorted_from"] = CameraToJson(undistortion->source);
    meta.camera = undistortion->target;
    spdlog::info("import: undistorted {} images into PINHOLE {}x{} (from {} {}x{})", frames.size(),
                 meta.camera.width, meta.camera.height, CameraModelName(undistortion->source.model),
                 undistortion->source.width, undistortion->source.height);
  } else if (rewritten > 0) {
    spdlog::info("import: {} images stored as PNG (EXIF orientation, grayscale or 16-bit)", rewritten);
  }
  meta.provenance = std::move(provenance);
  for (PendingFrame& p : frames) writer.AddFrame(std::move(p.frame), cv::Mat());
  writer.Finish(std::move(meta));
}

void SortByName(std::vector<PendingFrame>& frames) {
  std::stable_sort(frames.begin(), frames.end(),
                   [](const PendingFrame& a, const PendingFrame& b) { return NaturalLess(a.name, b.name); });
}

std::string Normal(const std::string& relative) { return fs::path(relative).lexically_normal().generic_string(); }

void ImportColmap(const ImportOptions& o, const fs::path& out) {
  const fs::path model_dir = FindColmapModel(o.in);
  ColmapModel model = ReadColmapModel(o.in);
  MAVIS_CHECK_INPUT(!model.images.empty(), "{}: the COLMAP model has no images", model_dir.string());
  // Where the images are: --images, else IN/images, else the folder above sparse/0, else IN:
  // the first of these that holds any of the model's images.
  std::vector<fs::path> roots;
  if (!o.images.empty()) roots = {o.images};
  else roots = {o.in / "images", model_dir.parent_path().parent_path() / "images", o.in};
  auto root = std::find_if(roots.begin(), roots.end(), [&](const fs::path& r) {
    return std::any_of(model.images.begin(), model.images.end(), [&](const ColmapImage& im) {
      return fs::is_regular_file(ResolveInside(r, im.name, "COLMAP image name"));
    });
  });
  if (root == roots.end()) {
    std::vector<std::string> names;
    for (const fs::path& r : roots) names.push_back(r.string());
    ThrowInput("none of the {} COLMAP images (e.g. '{}') is in {} (pass --images DIR)", model.images.size(),
               model.images.front().name, fmt::join(names, ", "));
  }

  CaptureLog meta;
  meta.camera = model.FindCamera(model.images.front().camera_id)->camera;
  meta.frame_rate = o.frame_rate;
  meta.exposure = 0.0;  // unknown
  meta.source = "import:colmap";
  std::vector<PendingFrame> frames;
  std::vector<std::string> missing;
  for (const ColmapImage& im : model.images) {
    const std::string where = fmt::format("{}: image {} '{}'", model_dir.string(), im.id, im.name);
    RequireOneCamera(meta.camera, model.FindCamera(im.camera_id)->camera, where);
    MAVIS_CHECK_INPUT(im.id >= 1, "{}: IMAGE_ID must be at least 1", where);
    PendingFrame p;
    p.name = im.name;
    p.source = ResolveInside(*root, im.name, where);
    if (!fs::is_regular_file(p.source)) {
      missing.push_back(im.name);
      continue;
    }
    p.frame.id = static_cast<int>(im.id - 1);
    p.frame.image = "frames/" + Normal(im.name);
    p.frame.world_from_cam = WorldFromColmapCam(im.cam_from_world);
    frames.push_back(std::move(p));
  }
  HandleMissing(missing, model.images.size(), o, model_dir.string());
  SortByName(frames);
  for (std::size_t i = 0; i < frames.size(); ++i) frames[i].frame.timestamp = static_cast<double>(i) / o.frame_rate;
  for (const ColmapPoint3D& p : model.points) meta.sparse_points.push_back({p.xyz, p.rgb, p.error});
  WriteLog(out, std::move(meta), std::move(frames), o, {{"from", "colmap"}});
}

void ImportNerfstudio(const ImportOptions& o, const fs::path& out) {
  const fs::path file = o.in / "transforms.json";
  const NerfstudioDataset ds = ReadNerfstudio(file);
  MAVIS_CHECK_INPUT(!ds.frames.empty(), "{}: no frames", file.string());
  CaptureLog meta;
  meta.camera = ds.frames.front().camera;
  meta.frame_rate = o.frame_rate;
  meta.exposure = 0.0;
  meta.source = "import:nerfstudio";
  std::vector<PendingFrame> frames;
  std::vector<std::string> missing;
  for (std::size_t i = 0; i < ds.frames.size(); ++i) {
    const NerfstudioFrame& f = ds.frames[i];
    const std::string where = fmt::format("{}: frames[{}]", file.string(), i);
    RequireOneCamera(meta.camera, f.camera, where);
    std::string rel = Normal(f.file_path);
    PendingFrame p;
    p.name = f.file_path;
    p.source = ResolveInside(o.in, rel, where + ": file_path");
    // Blender-style datasets leave out the extension.
    if (!fs::exists(p.source) && fs::path(rel).extension().empty() && fs::is_regular_file(p.source.string() + ".png")) {
      rel += ".png";
      p.source = ResolveInside(o.in, rel, where + ": file_path");
    }
    if (!fs::is_regular_file(p.source)) {
      missing.push_back(f.file_path);
      continue;
    }
    // images/ is where export puts them again; keeping it would nest a level per round trip.
    if (rel.rfind("images/", 0) == 0) rel = rel.substr(7);
    p.frame.image = "frames/" + rel;
    p.frame.world_from_cam = f.world_from_cam;
    frames.push_back(std::move(p));
  }
  HandleMissing(missing, ds.frames.size(), o, file.string());
  SortByName(frames);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    frames[i].frame.id = static_cast<int>(i);
    frames[i].frame.timestamp = static_cast<double>(i) / o.frame_rate;
  }
  if (auto it = ds.json.find("ply_file_path"); it != ds.json.end() && it->is_string()) {
    const fs::path ply = ResolveInside(o.in, it->get<std::string>(), file.string() + ": ply_file_path");
    if (fs::is_regular_file(ply)) meta.sparse_points = ReadSparsePoints(ply);
  }
  nlohmann::json provenance = {{"from", "nerfstudio"}};
  // instant-ngp's own keys, kept for the record (aabb_scale is its render volume, not ours).
  for (const char* key : {"aabb_scale", "scale", "offset"})
    if (auto it = ds.json.find(key); it != ds.json.end()) provenance[key] = nlohmann::json::parse(it->dump());
  WriteLog(out, std::move(meta), std::move(frames), o, std::move(provenance));
}

void ImportImages(const ImportOptions& o, const fs::path& out) {
  std::vector<fs::path> images;
  for (const auto& entry : fs::directory_iterator(o.in)) {
    if (entry.is_regular_file() && IsImageFile(entry.path())) {
      images.push_back(ResolveInside(o.in, entry.path().filename().string(), fmt::format("--in '{}'", o.in.string())));
    }
  }
  std::sort(images.begin(), images.end(), [](const fs::path& a, const fs::path& b) {
    return NaturalLess(a.filename().string(), b.filename().string());
  });
  MAVIS_CHECK_INPUT(!images.empty(), "--in '{}': no image files in the folder", o.in.string());
  const fs::path poses_path = o.poses.empty() ? o.in / "poses.tum" : o.poses;
  MAVIS_CHECK_INPUT(fs::is_regular_file(poses_path), "{}: no such pose file (pass --poses FILE)", poses_path.string());
  const std::vector<TimedPose> poses = ReadTum(poses_path);
  MAVIS_CHECK_INPUT(poses.size() == images.size(), "{}: {} poses for {} images in {} (one pose per image, in name order)",
                    poses_path.string(), poses.size(), images.size(), o.in.string());
  CaptureLog meta;
  if (!o.camera.empty()) {
    meta.camera = ParseCameraSpec(o.camera, "--camera");
  } else {
    const fs::path camera_json = o.in / "camera.json";
    MAVIS_CHECK_INPUT(fs::is_regular_file(camera_json), "{}: no such file (pass --camera \"MODEL W H P1,P2,...\")",
                      camera_json.string());
    meta.camera = CameraFromJson(ReadJsonFile(camera_json), camera_json.string());
  }
  meta.frame_rate = o.frame_rate;
  meta.exposure = 0.0;
  meta.source = "import:images";
  std::vector<PendingFrame> frames;
  for (std::size_t i = 0; i < images.size(); ++i) {
    PendingFrame p;
    p.source = images[i];
    p.name = images[i].filename().string();
    p.frame.id = static_cast<int>(i);
    p.frame.timestamp = poses[i].timestamp;
    p.frame.image = "frames/" + p.name;
    p.frame.world_from_cam = poses[i].pose;
    frames.push_back(std::move(p));
  }
  WriteLog(out, std::move(meta), std::move(frames), o, {{"from", "images"}});
}

std::string ImageName(const CaptureFrame& frame) {
  const std::string normal = Normal(frame.image);
  return normal.rfind("frames/", 0) == 0 ? normal.substr(7) : normal;
}

}  // namespace

bool NaturalLess(const std::string& a, const std::string& b) {
  const auto digit = [](char c) { return c >= '0' && c <= '9'; };
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (digit(a[i]) && digit(b[j])) {
      std::size_t ie = i, je = j;
      while (ie < a.size() && digit(a[ie])) ++ie;
      while (je < b.size() && digit(b[je])) ++je;
      // Compare the runs as numbers without parsing them: skip leading zeros, then length, then digits.
      std::size_t is = i, js = j;
      while (is + 1 < ie && a[is] == '0') ++is;
      while (js + 1 < je && b[js] == '0') ++js;
      if (ie - is != je - js) return ie - is < je - js;
      if (int c = a.compare(is, ie - is, b, js, je - js); c != 0) return c < 0;
      if (ie - i != je - j) return ie - i < je - j;  // equal numbers: "1" before "01"
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

Undistortion MakeUndistortion(const Camera& source) {
  source.Check("undistort");
  const Distortion8 d = source.distortion();
  // OpenCV puts the top-left pixel's centre at (0, 0), our cameras (as COLMAP) at (0.5, 0.5).
  const double cx = source.cx() - 0.5, cy = source.cy() - 0.5;
  const cv::Matx33d k(source.fx(), 0, cx, 0, source.fy(), cy, 0, 0, 1);
  const cv::Mat coefficients(1, 8, CV_64F, const_cast<double*>(d.data()));
  // Where the source image's border lands without distortion, at the same focal length: the
  // largest axis-aligned rectangle inside that curve holds only pixels the source covers.
  const int n = 256;
  std::vector<cv::Point2d> border;
  const double w = source.width - 1, h = source.height - 1;
  for (int i = 0; i <= n; ++i) {
    const double t = static_cast<double>(i) / n;
    border.insert(border.end(), {{0, t * h}, {w, t * h}, {t * w, 0}, {t * w, h}});
  }
  std::vector<cv::Point2d> moved;
  cv::undistortPoints(border, moved, k, coefficients, cv::noArray(), k);
  double left = -1e300, right = 1e300, top = -1e300, bottom = 1e300;
  for (std::size_t i = 0; i < moved.size(); i += 4) {
    left = std::max(left, moved[i].x);
    right = std::min(right, moved[i + 1].x);
    top = std::max(top, moved[i + 2].y);
    bottom = std::min(bottom, moved[i + 3].y);
  }
  const int x0 = static_cast<int>(std::ceil(std::max(0.0, left)));
  const int y0 = static_cast<int>(std::ceil(std::max(0.0, top)));
  const int x1 = static_cast<int>(std::floor(std::min(w, right)));
  const int y1 = static_cast<int>(std::floor(std::min(h, bottom)));
  MAVIS_CHECK_INPUT(2 * (x1 - x0 + 1) >= source.width && 2 * (y1 - y0 + 1) >= source.height,
                    "undistort: {} {}x{}: only {}x{} pixels would remain after cropping to the valid region; the "
                    "distortion is too strong to undistort at the same focal length (import without undistortion)",
                    CameraModelName(source.model), source.width, source.height, std::max(0, x1 - x0 + 1),
                    std::max(0, y1 - y0 + 1));
  Undistortion u;
  u.source = source;
  u.target = Camera::Pinhole(x1 - x0 + 1, y1 - y0 + 1, source.fx(), source.fy(), source.cx() - x0, source.cy() - y0);
  const cv::Matx33d target_k(source.fx(), 0, cx - x0, 0, source.fy(), cy - y0, 0, 0, 1);
  cv::initUndistortRectifyMap(k, coefficients, cv::noArray(), target_k, cv::Size(u.target.width, u.target.height),
                              CV_32FC1, u.map_x, u.map_y);
  return u;
}

cv::Mat Undistort(const Undistortion& undistortion, const cv::Mat& image) {
  MAVIS_CHECK_INPUT(image.cols == undistortion.source.width && image.rows == undistortion.source.height,
                    "undistort: image is {}x{}, the camera {}x{}", image.cols, image.rows, undistortion.source.width,
                    undistortion.source.height);
  cv::Mat out;
  // Bicubic: bilinear sampling at fractional offsets blurs, and triage scores these pixels.
  cv::remap(image, out, undistortion.map_x, undistortion.map_y, cv::INTER_CUBIC, cv::BORDER_REPLICATE);
  return out;
}

Camera ParseCameraSpec(const std::string& spec, const std::string& where) {
  std::istringstream ss(spec);
  std::string model, params;
  Camera camera;
  ss >> model >> camera.width >> camera.height >> params;
  MAVIS_CHECK_INPUT(!ss.fail(), "{} '{}': expected \"MODEL WIDTH HEIGHT P1,P2,...\"", where, spec);
  try {
    camera.model = CameraModelFromName(model);
  } catch (const InputError& e) {
    ThrowInput("{} '{}': {}", where, spec, e.what());
  }
  for (std::size_t start = 0; start <= params.size();) {
    std::size_t comma = params.find(',', start);
    if (comma == std::string::npos) comma = params.size();
    double v = 0;
    auto r = std::from_chars(params.data() + start, params.data() + comma, v);
    MAVIS_CHECK_INPUT(r.ec == std::errc() && r.ptr == params.data() + comma, "{} '{}': parameter '{}' is not a number",
                      where, spec, params.substr(start, comma - start));
    camera.params.push_back(v);
    start = comma + 1;
  }
  camera.Check(where);
  return camera;
}

ColmapModel ColmapModelFromLog(const CaptureLog& log) {
  ColmapModel model;
  model.cameras.push_back({1, log.camera});
  for (const CaptureFrame& f : log.frames) {
    MAVIS_CHECK_INPUT(f.id >= 0, "frame {}: COLMAP needs frame ids >= 0", f.id);
    ColmapImage im;
    im.id = static_cast<std::uint32_t>(f.id) + 1;
    im.cam_from_world = ColmapCamFromWorld(f.world_from_cam);
    im.name = ImageName(f);
    model.images.push_back(std::move(im));
  }
  for (std::size_t i = 0; i < log.sparse_points.size(); ++i) {
    const SparsePoint& p = log.sparse_points[i];
    model.points.push_back({i + 1, p.xyz, p.rgb, p.error, {}});
  }
  return model;
}

NerfstudioDataset NerfstudioFromLog(const CaptureLog& log, const std::string& image_prefix) {
  NerfstudioDataset ds;
  for (const CaptureFrame& f : log.frames) {
    NerfstudioFrame nf;
    nf.file_path = image_prefix + ImageName(f);
    nf.world_from_cam = f.world_from_cam;
    nf.camera = log.camera;
    ds.frames.push_back(std::move(nf));
  }
  if (!log.sparse_points.empty()) ds.json["ply_file_path"] = "sparse_pc.ply";
  return ds;
}

void ImportCaptureLog(const ImportOptions& options, const fs::path& out_log) {
  options.Check();
  CheckOutput(out_log, options.force);
  if (options.from == "colmap") ImportColmap(options, out_log);
  else if (options.from == "nerfstudio") ImportNerfstudio(options, out_log);
  else ImportImages(options, out_log);
  spdlog::info("imported {} from {} into capture log {}", options.from, options.in.string(), out_log.string());
}

void ExportCaptureLog(const fs::path& log_dir, const fs::path& out_dir, const ExportOptions& options) {
  options.Check();
  const CaptureLog log = ReadCaptureLog(log_dir);
  CheckOutput(out_dir, options.force);
  // Build the model before creating anything, so a log we cannot express writes nothing.
  const ColmapModel colmap = options.to == "colmap" ? ColmapModelFromLog(log) : ColmapModel{};
  const NerfstudioDataset ns = options.to == "nerfstudio" ? NerfstudioFromLog(log) : NerfstudioDataset{};
  if (options.to == "nerfstudio") FormatNerfstudio(ns);
  StagingDir staging(out_dir);
  for (const CaptureFrame& f : log.frames) {
    PlaceFile(FrameImagePath(log_dir, f), staging.path() / "images" / ImageName(f), options.link_images);
  }
  if (options.to == "colmap") {
    WriteColmapModel(staging.path() / "sparse" / "0", colmap);
  } else {
    WriteNerfstudio(staging.path() / "transforms.json", ns);
    if (!log.sparse_points.empty()) WriteSparsePoints(staging.path() / "sparse_pc.ply", log.sparse_points);
  }
  staging.Commit();
  spdlog::info("exported capture log {} as {} to {}", log_dir.string(), options.to, out_dir.string());
}

}  // namespace mavis
