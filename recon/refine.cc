#include "recon/refine.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <mutex>
#include <set>
#include <sstream>

#include <Eigen/Geometry>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/ply.h"
#include "core/stats.h"
#include "datasets/capture_log.h"
#include "datasets/colmap.h"
#include "datasets/point_cloud.h"
#include "datasets/site.h"
#include "datasets/tum.h"

namespace mavis {

namespace fs = std::filesystem;

void RefineOptions::Check() const {
  features.Check();
  matching.Check();
  refinement.Check();
  views.Check();
  MAVIS_CHECK_INPUT(map_point_radius > 0, "refine.map_point_radius: {} must be positive", map_point_radius);
  MAVIS_CHECK_INPUT(units == "auto" || units == "metres" || units == "scene",
                    "refine.units: '{}' must be auto, metres or scene", units);
  MAVIS_CHECK_INPUT(site.empty() || fs::is_directory(site), "refine.site: '{}' is not a folder", site.string());
  MAVIS_CHECK_INPUT(map.empty() || fs::is_regular_file(map), "refine.map: '{}' is not a file", map.string());
}

namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

std::set<int> ReadKeepList(const fs::path& path) {
  std::istringstream in(ReadTextFile(path));
  std::set<int> ids;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::size_t used = 0;
    int id = 0;
    try {
      id = std::stoi(line.substr(first), &used);
    } catch (const std::exception&) {
      ThrowInput("{}:{}: '{}' is not a frame id", path.string(), n, line);
    }
    MAVIS_CHECK_INPUT(line.find_first_not_of(" \t\r", first + used) == std::string::npos,
                      "{}:{}: '{}' is not a frame id", path.string(), n, line);
    ids.insert(id);
  }
  return ids;
}

nlohmann::json ErrorStats(const std::vector<double>& metres, const std::vector<double>& degrees) {
  return {{"median_m", Quantile(metres, 0.5)}, {"p95_m", Quantile(metres, 0.95)},
          {"median_deg", Quantile(degrees, 0.5)}, {"p95_deg", Quantile(degrees, 0.95)}};
}

// How far refine moved the refined frames from their priors (camera centres, m; rotations,
// deg): quantiles and a 12-bin histogram from 0 to the largest, what a user without ground
// truth can judge a refinement by.
// Counts of `values` in 12 equal bins over [0, top]; values above top count in the last bin.
nlohmann::json Histogram(const std::vector<double>& values, double top) {
  constexpr int kBins = 12;
  std::vector<int> counts(kBins, 0);
  for (double x : values) ++counts[top > 0 ? std::clamp(static_cast<int>(x / top * kBins), 0, kBins - 1) : 0];
  return {{"max", top}, {"counts", counts}};
}

nlohmann::json Corrections(const Reconstruction& rec) {
  std::vector<double> metres, degrees;
  for (const RefineImage& im : rec.images) {
    if (!im.refined) continue;
    const Rigid3d prior = im.prior_cam_from_world.Inverse(), refined = im.cam_from_world.Inverse();
    metres.push_back((prior.translation - refined.translation).norm());
    degrees.push_back(RotationAngleDeg(prior.rotation, refined.rotation));
  }
  if (metres.empty()) return {{"frames", 0}};
  nlohmann::json out = ErrorStats(metres, degrees);
  out["frames"] = metres.size();
  out["histogram_m"] = Histogram(metres, *std::max_element(metres.begin(), metres.end()));
  out["histogram_deg"] = Histogram(degrees, *std::max_element(degrees.begin(), degrees.end()));
  return out;
}

// Reprojection errors before (round 0: points triangulated at the prior poses) and after
// refinement, counted in the same 12 bins up to the prior errors' 99th percentile (larger
// errors in the last bin), so the two histograms compare bin for bin.
nlohmann::json ReprojectionHistograms(const PoseRefinementResult& r) {
  const std::vector<double>& before = r.reprojection_prior.errors;
  if (before.empty() || r.reprojection.errors.empty()) return nlohmann::json::object();
  const double top = std::max(before[std::min(before.size() - 1, before.size() * 99 / 100)], 1e-3);
  return {{"prior", Histogram(before, top)}, {"refined", Histogram(r.reprojection.errors, top)}};
}

// Errors after the similarity (Umeyama) that best maps the refined camera centres onto the true
// ones. Bundle adjustment fixes its gauge only through the priors: with perturbed priors the
// whole solution may sit slightly turned, shifted and scaled, which says nothing of its shape.
nlohmann::json AlignedErrors(const Reconstruction& rec, const std::vector<CaptureFrame>& frames) {
  std::vector<int> with_gt;
  for (std::size_t i = 0; i < frames.size(); ++i)
    if (frames[i].world_from_cam_gt) with_gt.push_back(static_cast<int>(i));
  Eigen::Matrix3Xd refined(3, with_gt.size()), truth(3, with_gt.size());
  for (std::size_t k = 0; k < with_gt.size(); ++k) {
    refined.col(k) = rec.images[with_gt[k]].cam_from_world.Inverse().translation;
    truth.col(k) = frames[with_gt[k]].world_from_cam_gt->translation;
  }
  const Eigen::Matrix4d sim = Eigen::umeyama(refined, truth, true);
  const double scale = sim.topLeftCorner<3, 3>().colwise().norm().mean();
  const Eigen::Quaterniond turn(Eigen::Matrix3d(sim.topLeftCorner<3, 3>() / scale));
  std::vector<double> metres, degrees;
  for (std::size_t k = 0; k < with_gt.size(); ++k) {
    const Rigid3d world_from_cam = rec.images[with_gt[k]].cam_from_world.Inverse();
    const Rigid3d& gt = *frames[with_gt[k]].world_from_cam_gt;
    const Eigen::Vector3d centre = scale * (turn * world_from_cam.translation) + sim.topRightCorner<3, 1>();
    metres.push_back((centre - gt.translation).norm());
    degrees.push_back(RotationAngleDeg(turn * world_from_cam.rotation, gt.rotation));
  }
  nlohmann::json out = ErrorStats(metres, degrees);
  out["alignment"] = {{"scale", scale}, {"rotation_deg", RotationAngleDeg(turn, Eigen::Quaterniond::Identity())},
                      {"translation_m", sim.topRightCorner<3, 1>().norm()}};
  return out;
}

// Mean colour of world points over the images that see them; `views[p]` lists image indices.
std::vector<std::array<std::uint8_t, 3>> Colours(const Reconstruction& rec, const fs::path& log_dir,
                                                 const std::vector<CaptureFrame>& frames,
                                                 const std::vector<Eigen::Vector3d>& points,
                                                 const std::vector<std::vector<int>>& views) {
  std::vector<std::vector<int>> by_image(rec.images.size());
  for (std::size_t p = 0; p < points.size(); ++p) {
    for (int i : views[p]) by_image[i].push_back(static_cast<int>(p));
  }
  std::vector<Eigen::Vector4d> sum(points.size(), Eigen::Vector4d::Zero());
  std::mutex mutex;
  ParallelFor(rec.images.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      if (by_image[i].empty()) continue;
      cv::Mat image = ReadImage(FrameImagePath(log_dir, frames[i]), 1 /* cv::IMREAD_COLOR */);
      std::vector<std::pair<int, Eigen::Vector4d>> local;
      for (int p : by_image[i]) {
        const Eigen::Vector3d x = rec.images[i].cam_from_world * points[p];
        if (x.z() <= 0.05) continue;
        const Eigen::Vector2d px = rec.camera.ImgFromCam(x);
        const int u = static_cast<int>(std::lround(px.x())), v = static_cast<int>(std::lround(px.y()));
        if (u < 0 || v < 0 || u >= image.cols || v >= image.rows) continue;
        const cv::Vec3b bgr = image.at<cv::Vec3b>(v, u);
        local.push_back({p, Eigen::Vector4d(bgr[2], bgr[1], bgr[0], 1.0)});
      }
      std::lock_guard<std::mutex> lock(mutex);
      for (const auto& [p, c] : local) sum[p] += c;
    }
  });
  std::vector<std::array<std::uint8_t, 3>> rgb(points.size(), {128, 128, 128});
  for (std::size_t p = 0; p < points.size(); ++p) {
    if (sum[p][3] <= 0) continue;
    for (int k = 0; k < 3; ++k) rgb[p][k] = static_cast<std::uint8_t>(std::lround(sum[p][k] / sum[p][3]));
  }
  return rgb;
}

void WritePointsPly(const fs::path& path, const std::vector<Eigen::Vector3d>& xyz,
                    const std::vector<std::array<std::uint8_t, 3>>& rgb) {
  PlyData ply;
  PlyElement& vertex = ply.Add("vertex");
  std::vector<float> x, y, z;
  std::vector<std::uint8_t> r, g, b;
  for (std::size_t i = 0; i < xyz.size(); ++i) {
    x.push_back(static_cast<float>(xyz[i].x()));
    y.push_back(static_cast<float>(xyz[i].y()));
    z.push_back(static_cast<float>(xyz[i].z()));
    r.push_back(rgb[i][0]);
    g.push_back(rgb[i][1]);
    b.push_back(rgb[i][2]);
  }
  vertex.Set("x", x);
  vertex.Set("y", y);
  vertex.Set("z", z);
  vertex.Set("red", r);
  vertex.Set("green", g);
  vertex.Set("blue", b);
  vertex.count = xyz.size();
  WritePly(path, ply);
}

nlohmann::json PoseJson(const Rigid3d& world_from_cam) {
  const Eigen::Quaterniond& q = world_from_cam.rotation;
  const Eigen::Vector3d& t = world_from_cam.translation;
  return {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()};
}

// The whole scene as one instance: the box of the triangulated points between their 1st and
// 99th percentiles on each axis (a few stray far points would otherwise set it), grown by 5 %.
void SetSceneExtent(const std::vector<Eigen::Vector3d>& points, const Reconstruction& rec, SiteInstance* instance) {
  MAVIS_CHECK_INPUT(!points.empty(), "refine: the whole scene was asked for, but no point was triangulated");
  Eigen::Vector3d min, max;
  for (int axis = 0; axis < 3; ++axis) {
    std::vector<double> v;
    for (const Eigen::Vector3d& p : points) v.push_back(p[axis]);
    min[axis] = Quantile(v, 0.01);
    max[axis] = Quantile(v, 0.99);
  }
  const Eigen::Vector3d grow = 0.05 * (max - min);
  instance->bbox_min = min - grow;
  instance->bbox_max = max + grow;
  instance->centre = (instance->bbox_min + instance->bbox_max) / 2;
  instance->size = instance->bbox_max - instance->bbox_min;
  spdlog::info("refine: the whole scene: box ({:.3g}, {:.3g}, {:.3g}) .. ({:.3g}, {:.3g}, {:.3g}) from {} points, seen "
               "by {} frames",
               instance->bbox_min.x(), instance->bbox_min.y(), instance->bbox_min.z(), instance->bbox_max.x(),
               instance->bbox_max.y(), instance->bbox_max.z(), points.size(), rec.images.size());
}

// The options with the scene depth resolved and, in scene units, every length scaled by
// depth / kDefaultSceneDepth. Says what it chose in `metrics`.
RefineOptions ResolveScale(const RefineOptions& given, const Reconstruction& rec, const CaptureLog& log,
                           nlohmann::json* metrics) {
  RefineOptions o = given;
  std::vector<Eigen::Vector3d> points;
  for (const SparsePoint& p : log.sparse_points) points.push_back(p.xyz);
  SceneDepth depth{o.matching.scene_depth, "given", 0};
  if (o.matching.scene_depth == 0) depth = EstimateSceneDepth(rec, points, o.matching.max_view_angle_deg);
  const bool unitless = log.source == "import:colmap" || log.source == "import:nerfstudio";
  const bool scene_units = o.units == "scene" || (o.units == "auto" && unitless);
  const double factor = scene_units ? depth.depth / kDefaultSceneDepth : 1.0;
  o.matching.scene_depth = depth.depth;
  o.matching.min_baseline *= factor;
  o.matching.max_baseline *= factor;
  o.refinement.min_depth *= factor;
  o.refinement.bundle_adjustment.prior_position_sigma *= factor;
  o.map_point_radius *= factor;
  o.views.occlusion_margin *= factor;
  o.views.point_margin *= factor;
  (*metrics)["scene"] = {{"depth", depth.depth}, {"depth_from", depth.source}, {"depth_frames", depth.frames},
                         {"units", scene_units ? "scene" : "metres"}, {"length_factor", factor}};
  if (depth.source == "default")
    spdlog::warn("refine: could not estimate the scene depth (no sparse points, no converging optical axes); "
                 "assuming {} (set matching.scene_depth)", kDefaultSceneDepth);
  spdlog::info("refine: scene depth {:.3g} ({}{}){}", depth.depth, depth.source,
               depth.frames ? fmt::format(", {} frames", depth.frames) : "",
               scene_units ? fmt::format("; lengths in scene units, x{:.3g}", factor) : "");
  return o;
}

ColmapModel ToColmap(const Reconstruction& rec) {
  ColmapModel model;
  model.cameras.push_back({1, rec.camera});
  std::vector<std::vector<std::int64_t>> ids(rec.images.size());
  for (std::size_t i = 0; i < rec.images.size(); ++i) ids[i].assign(rec.images[i].keypoints.size(), -1);
  std::uint64_t next = 1;
  for (const Point3D& p : rec.points) {
    if (!p.triangulated) continue;
    ColmapPoint3D cp;
    cp.id = next++;
    cp.xyz = p.xyz;
    cp.rgb = p.rgb;
    cp.error = p.error;
    for (const TrackElement& e : p.inliers) {
      if (rec.images[e.image].excluded) continue;
      cp.track.push_back({static_cast<std::uint32_t>(e.image + 1), static_cast<std::uint32_t>(e.keypoint)});
      ids[e.image][e.keypoint] = static_cast<std::int64_t>(cp.id);
    }
    model.points.push_back(std::move(cp));
  }
  for (std::size_t i = 0; i < rec.images.size(); ++i) {
    ColmapImage im;
    im.id = static_cast<std::uint32_t>(i + 1);
    im.cam_from_world = rec.images[i].cam_from_world;
    im.name = rec.images[i].name;
    im.points2d = rec.images[i].keypoints;
    im.point3d_ids = std::move(ids[i]);
    model.images.push_back(std::move(im));
  }
  return model;
}

}  // namespace

nlohmann::json RunRefine(const RefineOptions& given, const fs::path& log_dir, const fs::path* keep_list,
                         const fs::path* instances_json, const fs::path& out_dir) {
  given.Check();
  const auto start = std::chrono::steady_clock::now();
  nlohmann::json timings;
  const CaptureLog log = ReadCaptureLog(log_dir);
  MAVIS_CHECK_INPUT(!log.frames.empty(), "{}: the capture log has no frames", log_dir.string());

  // Frames the triage kept.
  std::vector<CaptureFrame> frames;
  std::vector<int> dropped_by_triage;
  if (keep_list) {
    const std::set<int> keep = ReadKeepList(*keep_list);
    for (const CaptureFrame& f : log.frames) {
      (keep.count(f.id) ? frames.push_back(f) : dropped_by_triage.push_back(f.id));
    }
    MAVIS_CHECK_INPUT(!frames.empty(), "{}: all {} frames of {} were dropped by triage; nothing to refine",
                      keep_list->string(), log.frames.size(), log_dir.string());
    spdlog::info("refine: {} of {} frames kept by triage", frames.size(), log.frames.size());
  } else {
    frames = log.frames;
  }
  std::vector<SiteInstance> instances;
  std::vector<bool> scene_extent;  // "extent": "scene": the box is what the triangulated points span
  if (instances_json) {
    const nlohmann::json doc = nlohmann::json::parse(ReadTextFile(*instances_json), nullptr, false);
    MAVIS_CHECK_INPUT(doc.is_object() && doc.contains("instances") && doc["instances"].is_array(),
                      "{}: not JSON of the form {{\"instances\": [...]}}", instances_json->string());
    const nlohmann::json& list = doc["instances"];
    for (std::size_t i = 0; i < list.size(); ++i) {
      instances.push_back(InstanceFromJson(list[i], fmt::format("{}: instances[{}]", instances_json->string(), i)));
      scene_extent.push_back(list[i].is_object() && list[i].value("extent", "") == "scene");
    }
  }

  Reconstruction rec;
  rec.camera = log.camera;
  rec.camera.Check(log_dir.string() + ": camera");
  for (const CaptureFrame& f : frames) {
    RefineImage im;
    im.frame_id = f.id;
    im.timestamp = f.timestamp;
    im.name = f.image;
    im.prior_cam_from_world = f.world_from_cam.Inverse();
    im.cam_from_world = im.prior_cam_from_world;
    rec.images.push_back(std::move(im));
  }

  nlohmann::json scale;
  const RefineOptions options = ResolveScale(given, rec, log, &scale);

  // Features.
  auto t0 = std::chrono::steady_clock::now();
  std::vector<cv::Mat> descriptors(frames.size());
  {
    Progress progress("features", static_cast<std::int64_t>(frames.size()));
    ParallelFor(frames.size(), [&](std::size_t begin, std::size_t end) {
      for (std::size_t i = begin; i < end; ++i) {
        const cv::Mat image = ReadImage(FrameImagePath(log_dir, frames[i]));
        MAVIS_CHECK_INPUT(image.cols == rec.camera.width && image.rows == rec.camera.height,
                          "{}: image is {}x{}, the camera says {}x{}", FrameImagePath(log_dir, frames[i]).string(),
                          image.cols, image.rows, rec.camera.width, rec.camera.height);
        FrameFeatures features = ExtractFeatures(options.features, image);
        rec.images[i].keypoints = std::move(features.keypoints);
        descriptors[i] = features.descriptors;
        progress.Add();
      }
    });
    progress.Finish();
  }
  for (const RefineImage& im : rec.images) {
    if (im.keypoints.empty()) spdlog::warn("refine: frame {} ({}) has no features; it stays at its prior", im.frame_id, im.name);
  }
  timings["features"] = Seconds(t0);

  // Matching guided by the priors.
  t0 = std::chrono::steady_clock::now();
  UndistortKeypoints(rec);
  const std::vector<std::pair<int, int>> pairs = SelectPairs(options.matching, rec);
  const BundleAdjustmentOptions& ba = options.refinement.bundle_adjustment;
  const PairTolerance tolerance =
      PairToleranceFromPriors(options.matching, rec.camera, ba.prior_position_sigma, ba.prior_rotation_sigma_deg);
  std::vector<PairMatches> matches(pairs.size());
  {
    Progress progress("matching", static_cast<std::int64_t>(pairs.size()));
    ParallelFor(pairs.size(), [&](std::size_t begin, std::size_t end) {
      for (std::size_t k = begin; k < end; ++k) {
        const auto [a, b] = pairs[k];
        matches[k] = MatchPair(options.matching, rec, a, b, descriptors[a], descriptors[b], tolerance);
        progress.Add();
      }
    });
    progress.Finish();
  }
  descriptors.clear();
  int verified_pairs = 0, prior_conflicts = 0;
  for (const PairMatches& m : matches) {
    verified_pairs += !m.matches.empty();
    if (!m.prior_conflict) continue;
    ++prior_conflicts;
    spdlog::debug("refine: pair {}-{} dropped: its relative pose is {:.1f} deg / {:.1f} deg (direction) off the priors'",
                  rec.images[m.image1].frame_id, rec.images[m.image2].frame_id, m.rotation_deviation_deg,
                  m.direction_deviation_deg);
  }
  const int conflicting_tracks = BuildTracks(matches, rec);
  spdlog::info("refine: {} candidate pairs, {} verified, {} dropped as contradicting the priors, {} tracks ({} dropped "
               "as inconsistent)",
               pairs.size(), verified_pairs, prior_conflicts, rec.points.size(), conflicting_tracks);
  timings["matching"] = Seconds(t0);

  // Bundle adjustment.
  t0 = std::chrono::steady_clock::now();
  if (rec.images.size() == 2) spdlog::warn("refine: only two frames; the priors carry most of the geometry");
  const PoseRefinementResult refinement = RefinePoses(options.refinement, rec);
  timings["bundle_adjustment"] = Seconds(t0);
  for (const RefineImage& im : rec.images) {
    if (!im.refined) spdlog::warn("refine: frame {} left at its prior: {}", im.frame_id, im.unrefined_reason);
  }

  // Outputs, staged so out_dir appears complete or not at all.
  t0 = std::chrono::steady_clock::now();
  StagingDir staging(out_dir);
  const fs::path& out = staging.path();
  std::vector<TimedPose> tum;
  for (const RefineImage& im : rec.images) tum.push_back({im.timestamp, im.cam_from_world.Inverse()});
  WriteTum(out / "poses.tum", tum);

  std::vector<Eigen::Vector3d> sparse;
  std::vector<std::vector<int>> sparse_views;
  std::vector<int> sparse_index(rec.points.size(), -1);
  for (std::size_t p = 0; p < rec.points.size(); ++p) {
    if (!rec.points[p].triangulated) continue;
    sparse_index[p] = static_cast<int>(sparse.size());
    sparse.push_back(rec.points[p].xyz);
    std::vector<int> v;
    for (const TrackElement& e : rec.points[p].inliers) v.push_back(e.image);
    sparse_views.push_back(std::move(v));
  }
  const auto sparse_rgb = Colours(rec, log_dir, frames, sparse, sparse_views);
  for (std::size_t p = 0; p < rec.points.size(); ++p) {
    if (sparse_index[p] >= 0) rec.points[p].rgb = sparse_rgb[sparse_index[p]];
  }
  WritePointsPly(out / "points.ply", sparse, sparse_rgb);
  fs::create_directories(out / "sparse");
  WriteColmapModel(out / "sparse", ToColmap(rec));

  std::string unrefined_csv = "frame,reason\n";
  nlohmann::json unrefined = nlohmann::json::array();
  for (const RefineImage& im : rec.images) {
    if (im.refined) continue;
    unrefined.push_back({{"frame", im.frame_id}, {"reason", im.unrefined_reason}});
    std::string reason = im.unrefined_reason;
    std::replace(reason.begin(), reason.end(), ',', ';');
    unrefined_csv += fmt::format("{},{}\n", im.frame_id, reason);
  }
  WriteFileAtomic(out / "unrefined.csv", unrefined_csv);

  // Per-instance view sets and initialisation points.
  nlohmann::json instance_metrics = nlohmann::json::array();
  if (!instances.empty()) {
    std::vector<Eigen::Vector3f> map_points;
    if (!options.map.empty()) map_points = ReadCloud(options.map).points;
    std::unique_ptr<Occluder> occluder;
    if (!options.site.empty()) occluder = Occluder::FromMesh(ReadSite(options.site).mesh);
    else if (!map_points.empty()) occluder = Occluder::FromPoints(map_points, static_cast<float>(options.map_point_radius));
    else if (std::find(scene_extent.begin(), scene_extent.end(), false) != scene_extent.end())
      spdlog::warn("refine: neither --site nor --map given; view sets use the frustum test only");
    fs::create_directories(out / "views");
    fs::create_directories(out / "points");
    for (std::size_t k = 0; k < instances.size(); ++k) {
      if (scene_extent[k]) SetSceneExtent(sparse, rec, &instances[k]);
      const SiteInstance& instance = instances[k];
      const InstanceViews views = scene_extent[k] ? SceneViews(options.views, rec, instance.id)
                                                  : SelectInstanceViews(options.views, rec, instance, occluder.get());
      const std::vector<Eigen::Vector3d> pts = InstancePoints(options.views, rec, map_points, instance);
      std::vector<std::vector<int>> pts_views(pts.size());
      for (std::size_t p = 0; p < pts.size(); ++p) {
        for (int i : views.train) {
          if (!occluder || occluder->Visible(rec.Centre(i), pts[p], options.views.occlusion_margin)) pts_views[p].push_back(i);
        }
      }
      WritePointsPly(out / "points" / fmt::format("{}.ply", instance.id), pts, Colours(rec, log_dir, frames, pts, pts_views));
      auto list = [&](const std::vector<int>& idx) {
        nlohmann::json a = nlohmann::json::array();
        for (int i : idx) {
          a.push_back({{"frame", rec.images[i].frame_id}, {"image", rec.images[i].name},
                       {"timestamp", rec.images[i].timestamp}, {"refined", rec.images[i].refined},
                       {"visible_fraction", views.visible_fraction[i]},
                       {"world_from_cam", PoseJson(rec.images[i].cam_from_world.Inverse())}});
        }
        return a;
      };
      const nlohmann::json view_doc = {
          {"instance", instance.id},
          {"log", fs::absolute(log_dir).lexically_normal().string()},
          {"camera", {{"model", CameraModelName(rec.camera.model)}, {"width", rec.camera.width},
                      {"height", rec.camera.height}, {"params", rec.camera.params}}},
          {"pose_format", "world_from_cam tx ty tz qx qy qz qw"},
          {"points", fmt::format("points/{}.ply", instance.id)},
          {"train", list(views.train)},
          {"test", list(views.test)}};
      WriteFileAtomic(out / "views" / fmt::format("{}.json", instance.id), view_doc.dump(2) + "\n");
      instance_metrics.push_back({{"instance", instance.id}, {"train", views.train.size()},
                                  {"test", views.test.size()}, {"points", pts.size()},
                                  {"bbox_min", {instance.bbox_min.x(), instance.bbox_min.y(), instance.bbox_min.z()}},
                                  {"bbox_max", {instance.bbox_max.x(), instance.bbox_max.y(), instance.bbox_max.z()}}});
      if (scene_extent[k]) instance_metrics.back()["extent"] = "scene";
      if (views.train.empty()) spdlog::warn("refine: no frame sees instance {}", instance.id);
    }
  }

  // Metrics, with accuracy when the log has ground truth.
  nlohmann::json metrics = {
      {"frames", log.frames.size()},
      {"kept_by_triage", frames.size()},
      {"dropped_by_triage", dropped_by_triage},
      {"scene", scale["scene"]},
      {"candidate_pairs", pairs.size()},
      {"verified_pairs", verified_pairs},
      {"prior_conflict_pairs", prior_conflicts},
      {"tracks", rec.points.size()},
      {"points", sparse.size()},
      {"refined", refinement.refined},
      {"unrefined", unrefined},
      {"reprojection", refinement.reprojection.ToJson()},
      {"refinement", refinement.ToJson()},
      {"instances", instance_metrics}};
  metrics["corrections"] = Corrections(rec);
  metrics["reprojection_prior"] = refinement.reprojection_prior.ToJson();
  metrics["reprojection_histograms"] = ReprojectionHistograms(refinement);
  std::vector<double> pm, pd, rm, rd;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (!frames[i].world_from_cam_gt) continue;
    const Rigid3d& gt = *frames[i].world_from_cam_gt;
    const Rigid3d prior = rec.images[i].prior_cam_from_world.Inverse();
    const Rigid3d refined = rec.images[i].cam_from_world.Inverse();
    pm.push_back((prior.translation - gt.translation).norm());
    pd.push_back(RotationAngleDeg(prior.rotation, gt.rotation));
    rm.push_back((refined.translation - gt.translation).norm());
    rd.push_back(RotationAngleDeg(refined.rotation, gt.rotation));
  }
  if (!pm.empty()) {
    metrics["accuracy"] = {{"prior", ErrorStats(pm, pd)}, {"refined", ErrorStats(rm, rd)}};
    if (pm.size() >= 3) metrics["accuracy"]["refined_aligned"] = AlignedErrors(rec, frames);
  }
  timings["outputs"] = Seconds(t0);
  timings["total"] = Seconds(start);
  metrics["seconds"] = timings;
  WriteFileAtomic(out / "metrics.json", metrics.dump(2) + "\n");
  staging.Commit();
  spdlog::info("refine: {} of {} frames refined, mean reprojection error {:.3f} px, wrote {}", refinement.refined,
               rec.images.size(), refinement.reprojection.mean, out_dir.string());
  return metrics;
}

}  // namespace mavis
