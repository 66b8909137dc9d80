#include "datasets/import_export.h"

#include <algorithm>
#include <charconv>
#include <sstream>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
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

void CheckImageSize(const fs::path& image, const Camera& camera) {
  const cv::Mat m = ReadImage(image);
  MAVIS_CHECK_INPUT(m.cols == camera.width && m.rows == camera.height, "{}: image is {}x{} but the camera is {}x{}",
                    image.string(), m.cols, m.rows, camera.width, camera.height);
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
};

void WriteLog(const fs::path& out, CaptureLog meta, const std::vector<PendingFrame>& frames, bool link) {
  MAVIS_CHECK_INPUT(!frames.empty(), "the dataset has no frames");
  CheckImageSize(frames.front().source, meta.camera);
  CaptureLogWriter writer(out);
  for (const PendingFrame& p : frames) {
    PlaceFile(p.source, FrameImagePath(writer.staging_dir(), p.frame), link);
    writer.AddFrame(p.frame, cv::Mat());
  }
  writer.Finish(std::move(meta));
}

std::string Normal(const std::string& relative) { return fs::path(relative).lexically_normal().generic_string(); }

void ImportColmap(const ImportOptions& o, const fs::path& out) {
  const fs::path model_dir = FindColmapModel(o.in);
  ColmapModel model = ReadColmapModel(o.in);
  MAVIS_CHECK_INPUT(!model.images.empty(), "{}: the COLMAP model has no images", model_dir.string());
  std::stable_sort(model.images.begin(), model.images.end(),
                   [](const ColmapImage& a, const ColmapImage& b) { return a.name < b.name; });
  // Where the images are: --images, else IN/images, else the folder above sparse/0, else IN.
  std::vector<fs::path> roots;
  if (!o.images.empty()) roots = {o.images};
  else roots = {o.in / "images", model_dir.parent_path().parent_path() / "images", o.in};
  const std::string& first = model.images.front().name;
  auto root = std::find_if(roots.begin(), roots.end(), [&](const fs::path& r) {
    return fs::is_regular_file(ResolveInside(r, first, "COLMAP image name"));
  });
  if (root == roots.end()) {
    std::vector<std::string> names;
    for (const fs::path& r : roots) names.push_back(r.string());
    ThrowInput("COLMAP image '{}' not found in {} (pass --images DIR)", first, fmt::join(names, ", "));
  }

  CaptureLog meta;
  meta.camera = model.FindCamera(model.images.front().camera_id)->camera;
  meta.frame_rate = o.frame_rate;
  meta.exposure = 0.0;  // unknown
  meta.source = "import:colmap";
  std::vector<PendingFrame> frames;
  for (std::size_t i = 0; i < model.images.size(); ++i) {
    const ColmapImage& im = model.images[i];
    const std::string where = fmt::format("{}: image {} '{}'", model_dir.string(), im.id, im.name);
    RequireOneCamera(meta.camera, model.FindCamera(im.camera_id)->camera, where);
    MAVIS_CHECK_INPUT(im.id >= 1, "{}: IMAGE_ID must be at least 1", where);
    PendingFrame p;
    p.source = ResolveInside(*root, im.name, where);
    MAVIS_CHECK_INPUT(fs::is_regular_file(p.source), "{}: no such image file {}", where, p.source.string());
    p.frame.id = static_cast<int>(im.id - 1);
    p.frame.timestamp = static_cast<double>(i) / o.frame_rate;
    p.frame.image = "frames/" + Normal(im.name);
    p.frame.world_from_cam = WorldFromColmapCam(im.cam_from_world);
    frames.push_back(std::move(p));
  }
  for (const ColmapPoint3D& p : model.points) meta.sparse_points.push_back({p.xyz, p.rgb, p.error});
  WriteLog(out, std::move(meta), frames, o.link_images);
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
  for (std::size_t i = 0; i < ds.frames.size(); ++i) {
    const NerfstudioFrame& f = ds.frames[i];
    const std::string where = fmt::format("{}: frames[{}]", file.string(), i);
    RequireOneCamera(meta.camera, f.camera, where);
    std::string rel = Normal(f.file_path);
    PendingFrame p;
    p.source = ResolveInside(o.in, rel, where + ": file_path");
    // Blender-style datasets leave out the extension.
    if (!fs::exists(p.source) && fs::path(rel).extension().empty() && fs::is_regular_file(p.source.string() + ".png")) {
      rel += ".png";
      p.source = ResolveInside(o.in, rel, where + ": file_path");
    }
    // images/ is where export puts them again; keeping it would nest a level per round trip.
    if (rel.rfind("images/", 0) == 0) rel = rel.substr(7);
    MAVIS_CHECK_INPUT(fs::is_regular_file(p.source), "{}: file_path '{}': no such image file", where, f.file_path);
    p.frame.id = static_cast<int>(i);
    p.frame.timestamp = static_cast<double>(i) / o.frame_rate;
    p.frame.image = "frames/" + rel;
    p.frame.world_from_cam = f.world_from_cam;
    frames.push_back(std::move(p));
  }
  if (auto it = ds.json.find("ply_file_path"); it != ds.json.end() && it->is_string()) {
    const fs::path ply = ResolveInside(o.in, it->get<std::string>(), file.string() + ": ply_file_path");
    if (fs::is_regular_file(ply)) meta.sparse_points = ReadSparsePoints(ply);
  }
  WriteLog(out, std::move(meta), frames, o.link_images);
}

void ImportImages(const ImportOptions& o, const fs::path& out) {
  std::vector<fs::path> images;
  for (const auto& entry : fs::directory_iterator(o.in)) {
    if (entry.is_regular_file() && IsImageFile(entry.path())) {
      images.push_back(ResolveInside(o.in, entry.path().filename().string(), fmt::format("--in '{}'", o.in.string())));
    }
  }
  std::sort(images.begin(), images.end());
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
    p.frame.id = static_cast<int>(i);
    p.frame.timestamp = poses[i].timestamp;
    p.frame.image = "frames/" + images[i].filename().string();
    p.frame.world_from_cam = poses[i].pose;
    frames.push_back(std::move(p));
  }
  WriteLog(out, std::move(meta), frames, o.link_images);
}

std::string ImageName(const CaptureFrame& frame) {
  const std::string normal = Normal(frame.image);
  return normal.rfind("frames/", 0) == 0 ? normal.substr(7) : normal;
}

}  // namespace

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
