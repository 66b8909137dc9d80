#include "splatting/trainer.h"

#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>
#include <unordered_map>

#include <Eigen/Eigenvalues>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/log.h"
#include "core/voxel.h"
#include "splatting/adam.h"
#include "splatting/density.h"
#include "splatting/loss.h"
#include "splatting/sh.h"

namespace mavis {

void SplatOptions::Check() const {
  auto positive = [](double v, const char* name) { MAVIS_CHECK_INPUT(v > 0 && std::isfinite(v), "splat options: {} must be positive, got {}", name, v); };
  MAVIS_CHECK_INPUT(iterations >= 1, "splat options: iterations must be >= 1, got {}", iterations);
  MAVIS_CHECK_INPUT(sh_degree >= 0 && sh_degree <= kMaxShDegree, "splat options: sh_degree must be 0..3, got {}", sh_degree);
  MAVIS_CHECK_INPUT(sh_degree_every >= 1, "splat options: sh_degree_every must be >= 1, got {}", sh_degree_every);
  positive(lr_position, "lr_position");
  positive(lr_position_final, "lr_position_final");
  positive(lr_sh_dc, "lr_sh_dc");
  positive(lr_sh_rest, "lr_sh_rest");
  positive(lr_opacity, "lr_opacity");
  positive(lr_scale, "lr_scale");
  positive(lr_rotation, "lr_rotation");
  positive(densify_grad_threshold, "densify_grad_threshold");
  positive(percent_dense, "percent_dense");
  positive(near, "near");
  MAVIS_CHECK_INPUT(lambda_dssim >= 0 && lambda_dssim <= 1, "splat options: lambda_dssim must be in [0, 1], got {}", lambda_dssim);
  MAVIS_CHECK_INPUT(densify_every >= 1, "splat options: densify_every must be >= 1, got {}", densify_every);
  MAVIS_CHECK_INPUT(min_opacity >= 0 && min_opacity < 1, "splat options: min_opacity must be in [0, 1), got {}", min_opacity);
  MAVIS_CHECK_INPUT(opacity_reset_every >= 0, "splat options: opacity_reset_every must be >= 0, got {}", opacity_reset_every);
  MAVIS_CHECK_INPUT(max_gaussians >= 0, "splat options: max_gaussians must be >= 0, got {}", max_gaussians);
  MAVIS_CHECK_INPUT(random_init >= 1, "splat options: random_init must be >= 1, got {}", random_init);
  MAVIS_CHECK_INPUT(test_every >= 0, "splat options: test_every must be >= 0, got {}", test_every);
  MAVIS_CHECK_INPUT(checkpoint_every >= 0, "splat options: checkpoint_every must be >= 0, got {}", checkpoint_every);
  MAVIS_CHECK_INPUT(halt_after >= 0, "splat options: halt_after must be >= 0, got {}", halt_after);
  MAVIS_CHECK_INPUT(curve_every >= 0, "splat options: curve_every must be >= 0, got {}", curve_every);
  MAVIS_CHECK_INPUT(curve_test_every >= 0, "splat options: curve_test_every must be >= 0, got {}", curve_test_every);
  for (double c : background) MAVIS_CHECK_INPUT(c >= 0 && c <= 1, "splat options: background values must be in [0, 1], got {}", c);
  MAVIS_CHECK_INPUT(resolution_levels >= 0 && resolution_levels <= 4, "splat options: resolution_levels must be 0..4, got {}", resolution_levels);
  // At 1 the run would never train at the full size it is scored at.
  MAVIS_CHECK_INPUT(resolution_until >= 0 && (resolution_until < 1 || resolution_levels == 0),
                    "splat options: resolution_until must be in [0, 1) (at 1 the run never trains at full size), got {}",
                    resolution_until);
  for (const std::string& name : test_views) MAVIS_CHECK_INPUT(!name.empty(), "splat options: test_views has an empty name");
  MAVIS_CHECK_INPUT(sh_rest_every >= 1, "splat options: sh_rest_every must be >= 1, got {}", sh_rest_every);
  MAVIS_CHECK_INPUT(batch_views >= 1 && batch_views <= 64, "splat options: batch_views must be 1..64, got {}", batch_views);
  // Densification, resets and checkpoints fall between Adam steps, so a batch never straddles them.
  for (const auto& [value, name] : {std::pair{densify_every, "densify_every"}, {opacity_reset_every, "opacity_reset_every"},
                                    {checkpoint_every, "checkpoint_every"}, {halt_after, "halt_after"}})
    MAVIS_CHECK_INPUT(value % batch_views == 0, "splat options: {} ({}) must be a multiple of batch_views ({})", name,
                      value, batch_views);
  MAVIS_CHECK_INPUT(pose_from >= 1, "splat options: pose_from must be >= 1, got {}", pose_from);
  positive(lr_pose_translation, "lr_pose_translation");
  positive(lr_pose_rotation, "lr_pose_rotation");
  MAVIS_CHECK_INPUT(align_steps >= 0, "splat options: align_steps must be >= 0, got {}", align_steps);
  MAVIS_CHECK_INPUT(align_downscale >= 1, "splat options: align_downscale must be >= 1, got {}", align_downscale);
  positive(align_lr_translation, "align_lr_translation");
  positive(align_lr_rotation, "align_lr_rotation");
}

RasterCamera DownscaleCamera(const RasterCamera& camera, int factor) {
  if (factor <= 1) return camera;
  RasterCamera c = camera;
  c.width = camera.width / factor, c.height = camera.height / factor;
  c.fx = camera.fx / factor, c.fy = camera.fy / factor;
  c.cx = (camera.cx + 0.5) / factor - 0.5, c.cy = (camera.cy + 0.5) / factor - 0.5;
  return c;
}

void DownscaleImage(const std::vector<float>& image, int width, int height, int factor, std::vector<float>* out) {
  const int w = width / factor, h = height / factor;
  out->resize(3 * std::size_t(w) * h);
  const float scale = 1.0f / float(factor * factor);
  for (int c = 0; c < 3; ++c) {
    const float* src = image.data() + std::size_t(c) * width * height;
    float* dst = out->data() + std::size_t(c) * w * h;
    for (int y = 0; y < h; ++y) {
      float* row = dst + std::size_t(y) * w;
      std::fill_n(row, w, 0.0f);
      for (int dy = 0; dy < factor; ++dy) {
        const float* s = src + std::size_t(y * factor + dy) * width;
        for (int x = 0; x < w; ++x)
          for (int dx = 0; dx < factor; ++dx) row[x] += s[x * factor + dx];
      }
      for (int x = 0; x < w; ++x) row[x] *= scale;
    }
  }
}

int ResolutionFactor(const SplatOptions& options, int it, int width, int height) {
  if (options.resolution_levels == 0 || options.resolution_until <= 0) return 1;
  const double progress = double(it - 1) / options.iterations / options.resolution_until;
  if (progress >= 1) return 1;
  int factor = 1 << (options.resolution_levels - int(progress * options.resolution_levels));
  // Never below 16 pixels a side (one tile): tiny views would learn nothing.
  while (factor > 1 && (width / factor < 16 || height / factor < 16)) factor /= 2;
  return factor;
}

double SceneExtent(const std::vector<TrainingView>& views) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> centers;
  for (const auto& v : views) centers.push_back(v.camera.cam_from_world.Inverse().translation);
  for (const auto& c : centers) mean += c;
  mean /= std::max<std::size_t>(1, centers.size());
  double radius = 0;
  for (const auto& c : centers) radius = std::max(radius, (c - mean).norm());
  return std::max(radius * 1.1, 1e-3);
}

namespace {

constexpr char kCheckpointMagic[8] = {'M', 'V', 'S', 'P', 'L', 'C', 'K', '\n'};
constexpr std::uint32_t kCheckpointVersion = 2;  // 2: per-view pose corrections

float Logit(float p) { return std::log(p / (1.0f - p)); }

// Mean squared distance to the 3 nearest neighbours, on a uniform grid (hand-written: a few
// lines instead of a k-d tree dependency for a one-off initialisation).
std::vector<float> NeighbourDistance2(const std::vector<Eigen::Vector3f>& pts) {
  const std::size_t n = pts.size();
  std::vector<float> out(n, 1e-4f);
  if (n < 2) return out;
  Eigen::Vector3f lo = pts[0], hi = pts[0];
  for (const auto& p : pts) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const Eigen::Vector3f size = (hi - lo).cwiseMax(1e-6f);
  const float cell = std::max(1e-6f, std::cbrt(size.prod() / float(n)) * 2.0f);
  // Cells counted from `lo`, a few points each.
  auto key = [](int x, int y, int z) { return VoxelKey(x, y, z); };
  std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> grid;
  auto coord = [&](const Eigen::Vector3f& p) { return ((p - lo) / cell).array().floor().cast<int>().eval(); };
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = coord(pts[i]);
    grid[key(c[0], c[1], c[2])].push_back(std::uint32_t(i));
  }
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = coord(pts[i]);
    float best[3] = {1e30f, 1e30f, 1e30f};
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const auto it = grid.find(key(c[0] + dx, c[1] + dy, c[2] + dz));
          if (it == grid.end()) continue;
          for (std::uint32_t j : it->second) {
            if (j == i) continue;
            const float d = (pts[j] - pts[i]).squaredNorm();
            if (d < best[2]) {
              best[2] = d;
              std::sort(best, best + 3);
            }
          }
        }
    float sum = 0;
    int found = 0;
    for (float b : best)
      if (b < 1e29f) sum += b, ++found;
    out[i] = found > 0 ? std::max(sum / found, 1e-10f) : cell * cell;
  }
  return out;
}

// The point all optical axes pass closest to (least squares), where a capture looks.
Eigen::Vector3d LookAt(const std::vector<TrainingView>& views) {
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero(), mean = Eigen::Vector3d::Zero(), mean_dir = Eigen::Vector3d::Zero();
  for (const auto& v : views) {
    const Rigid3d world_from_cam = v.camera.cam_from_world.Inverse();
    const Eigen::Vector3d d = world_from_cam.rotation * Eigen::Vector3d::UnitZ();
    const Eigen::Matrix3d p = Eigen::Matrix3d::Identity() - d * d.transpose();
    a += p, b += p * world_from_cam.translation;
    mean += world_from_cam.translation, mean_dir += d;
  }
  mean /= double(views.size());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(a, Eigen::EigenvaluesOnly);
  if (eig.eigenvalues()[0] > 1e-3 * eig.eigenvalues()[2]) return a.ldlt().solve(b);
  return mean + mean_dir.normalized() * SceneExtent(views);  // parallel axes: look ahead
}

// Adam on a 6-DoF pose correction (left se(3) perturbation), in double.
struct PoseAdam {
  static constexpr int kValues = 7 + 6 + 6 + 1;  // correction (qw qx qy qz tx ty tz), m, v, step
  Rigid3d correction;
  double m[6] = {0, 0, 0, 0, 0, 0}, v[6] = {0, 0, 0, 0, 0, 0};
  double step = 0;

  // Moves the correction against `grad` (dL/dxi at the corrected pose).
  void Step(const float grad[6], double lr_translation, double lr_rotation) {
    step += 1;
    const double bc1 = 1 - std::pow(0.9, step), bc2 = 1 - std::pow(0.999, step);
    double xi[6];
    for (int k = 0; k < 6; ++k) {
      m[k] = 0.9 * m[k] + 0.1 * grad[k];
      v[k] = 0.999 * v[k] + 0.001 * double(grad[k]) * grad[k];
      xi[k] = -(k < 3 ? lr_translation : lr_rotation) * (m[k] / bc1) / (std::sqrt(v[k] / bc2) + 1e-15);
    }
    correction = PoseExp(xi) * correction;
  }
  void Save(double* out) const {
    const Eigen::Quaterniond& q = correction.rotation;
    const double head[7] = {q.w(), q.x(), q.y(), q.z(), correction.translation.x(), correction.translation.y(), correction.translation.z()};
    std::copy(head, head + 7, out);
    std::copy(m, m + 6, out + 7);
    std::copy(v, v + 6, out + 13);
    out[19] = step;
  }
  void Load(const double* in) {
    correction.rotation = Eigen::Quaterniond(in[0], in[1], in[2], in[3]);
    correction.translation = Eigen::Vector3d(in[4], in[5], in[6]);
    std::copy(in + 7, in + 13, m);
    std::copy(in + 13, in + 19, v);
    step = in[19];
  }
};

struct Checkpoint {
  int iteration = 0;
  Gaussians model;
  Adam adam;
  DensityStats stats;
  std::string rng;
  std::vector<int> queue;
  std::vector<double> poses;  // PoseAdam::kValues per view when poses are optimised, else empty
};

void AppendBytes(std::string* out, const void* p, std::size_t n) { out->append(static_cast<const char*>(p), n); }
template <typename T>
void AppendVector(std::string* out, const std::vector<T>& v) {
  const std::uint64_t n = v.size();
  AppendBytes(out, &n, sizeof(n));
  AppendBytes(out, v.data(), n * sizeof(T));
}

void WriteCheckpoint(const std::filesystem::path& path, const Checkpoint& c) {
  std::string out(kCheckpointMagic, sizeof(kCheckpointMagic));
  AppendBytes(&out, &kCheckpointVersion, sizeof(kCheckpointVersion));
  AppendBytes(&out, &c.iteration, sizeof(c.iteration));
  AppendBytes(&out, &c.adam.step, sizeof(c.adam.step));
  for (const Gaussians* g : {&c.model, &c.adam.m, &c.adam.v}) g->ForEachGroup([&](const std::vector<float>& v, int) { AppendVector(&out, v); });
  AppendVector(&out, c.stats.grad_accum);
  AppendVector(&out, c.stats.count);
  AppendVector(&out, c.stats.max_radius);
  AppendVector(&out, c.queue);
  AppendVector(&out, std::vector<char>(c.rng.begin(), c.rng.end()));
  AppendVector(&out, c.poses);
  WriteFileAtomic(path, out);
}

class Reader {
 public:
  Reader(std::string data, std::filesystem::path path) : data_(std::move(data)), path_(std::move(path)) {}
  void Bytes(void* p, std::size_t n) {
    MAVIS_CHECK_INPUT(n <= data_.size() - pos_, "{}: truncated checkpoint", path_.string());
    if (n > 0) std::memcpy(p, data_.data() + pos_, n);  // an empty vector's data() may be null
    pos_ += n;
  }
  template <typename T>
  void Vector(std::vector<T>* v) {
    std::uint64_t n = 0;
    Bytes(&n, sizeof(n));
    // Divided, not multiplied: n * sizeof(T) wraps for n >= 2^62 and would pass.
    MAVIS_CHECK_INPUT(n <= (data_.size() - pos_) / sizeof(T), "{}: truncated checkpoint", path_.string());
    v->resize(n);
    Bytes(v->data(), n * sizeof(T));
  }
  bool AtEnd() const { return pos_ == data_.size(); }

 private:
  std::string data_;
  std::size_t pos_ = 0;
  std::filesystem::path path_;
};

Checkpoint ReadCheckpoint(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  MAVIS_CHECK_INPUT(in.good(), "{}: cannot open checkpoint", path.string());
  std::stringstream buffer;
  buffer << in.rdbuf();
  Reader r(buffer.str(), path);
  char magic[8];
  std::uint32_t version = 0;
  r.Bytes(magic, 8);
  MAVIS_CHECK_INPUT(std::memcmp(magic, kCheckpointMagic, 8) == 0, "{}: not a mavis splat checkpoint", path.string());
  r.Bytes(&version, sizeof(version));
  MAVIS_CHECK_INPUT(version == 1 || version == kCheckpointVersion, "{}: checkpoint version {} (expected {})", path.string(), version, kCheckpointVersion);
  Checkpoint c;
  r.Bytes(&c.iteration, sizeof(c.iteration));
  r.Bytes(&c.adam.step, sizeof(c.adam.step));
  for (Gaussians* g : {&c.model, &c.adam.m, &c.adam.v}) g->ForEachGroup([&](std::vector<float>& v, int) { r.Vector(&v); });
  r.Vector(&c.stats.grad_accum);
  r.Vector(&c.stats.count);
  r.Vector(&c.stats.max_radius);
  r.Vector(&c.queue);
  std::vector<char> rng;
  r.Vector(&rng);
  c.rng.assign(rng.begin(), rng.end());
  if (version >= 2) r.Vector(&c.poses);
  MAVIS_CHECK_INPUT(r.AtEnd(), "{}: checkpoint has bytes after its last field", path.string());
  // Every per-Gaussian array, of the model and of both Adam moments, as long as the model says.
  const std::size_t n = c.model.size();
  bool consistent = c.stats.count.size() == n && c.stats.grad_accum.size() == n && c.stats.max_radius.size() == n;
  for (Gaussians* g : {&c.model, &c.adam.m, &c.adam.v})
    g->ForEachGroup([&](const std::vector<float>& v, int k) { consistent = consistent && v.size() == n * k; });
  MAVIS_CHECK_INPUT(consistent, "{}: checkpoint arrays disagree in size", path.string());
  return c;
}

// Gaussians in front of the camera whose centre projects inside an enlarged image.
std::size_t CountInFront(const Gaussians& m, const RasterCamera& cam) {
  const Eigen::Matrix3f r = cam.cam_from_world.rotation.toRotationMatrix().cast<float>();
  const Eigen::Vector3f t = cam.cam_from_world.translation.cast<float>();
  std::size_t count = 0;
  for (std::size_t i = 0; i < m.size(); ++i) {
    const Eigen::Vector3f x = r * Eigen::Vector3f(m.means[3 * i], m.means[3 * i + 1], m.means[3 * i + 2]) + t;
    if (!(x.z() > cam.near)) continue;
    const float u = float(cam.fx) * x.x() / x.z() + float(cam.cx), v = float(cam.fy) * x.y() / x.z() + float(cam.cy);
    if (u > -cam.width && u < 2 * cam.width && v > -cam.height && v < 2 * cam.height) ++count;
  }
  return count;
}

// Where the initial Gaussians come from, for the log and metrics.json.
std::string InitDescription(const SplatOptions& options, const TrainingData& data) {
  if (data.points.empty()) return fmt::format("{} random points where the cameras look (no points in the data)", options.random_init);
  return data.points_source.empty() ? fmt::format("{} given points", data.points.size()) : data.points_source;
}

double PeakMemoryMb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;
}

// curve.csv: per window of curve_every iterations the mean training loss and PSNR, and the
// held-out PSNR where it was measured (empty elsewhere). No times, so a rerun gives the same bytes.
class TrainingCurve {
 public:
  static constexpr const char* kHeader = "iteration,loss,psnr,gaussians,test_psnr,test_psnr_masked";

  // Keeps the rows of an earlier run up to `iteration` (a resume); a missing file is no curve.
  void Resume(const std::filesystem::path& path, int iteration) {
    if (!std::filesystem::exists(path)) return;
    std::istringstream in(ReadTextFile(path));
    std::string line;
    std::getline(in, line);
    if (line != kHeader) return;  // another layout: start the curve over
    while (std::getline(in, line)) {
      const int it = std::atoi(line.c_str());
      if (it >= 1 && it <= iteration) text_ += line + "\n";
    }
  }
  void Add(double loss, double psnr) { loss_sum_ += loss, psnr_sum_ += psnr, ++n_; }
  // Closes the window at `it`; `test` holds EvaluateSplat's figures or is null.
  void Row(int it, std::size_t gaussians, const nlohmann::json& test) {
    const auto figure = [&](const char* key) {
      return test.is_object() && test.contains(key) && test[key].is_number() ? fmt::format("{:.6f}", test[key].get<double>())
                                                                              : std::string();
    };
    text_ += fmt::format("{},{:.6f},{:.6f},{},{},{}\n", it, n_ > 0 ? loss_sum_ / n_ : NAN, n_ > 0 ? psnr_sum_ / n_ : NAN,
                         gaussians, figure("psnr"), figure("psnr_masked"));
    loss_sum_ = psnr_sum_ = 0, n_ = 0;
  }
  void Write(const std::filesystem::path& path) const { WriteFileAtomic(path, std::string(kHeader) + "\n" + text_); }

 private:
  std::string text_;
  double loss_sum_ = 0, psnr_sum_ = 0;
  int n_ = 0;
};

}  // namespace

cv::Mat RenderToBgr8(const std::vector<float>& planar, int width, int height) {
  cv::Mat out(height, width, CV_8UC3);
  const std::size_t hw = std::size_t(width) * height;
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const std::size_t i = std::size_t(y) * width + x;
      for (int c = 0; c < 3; ++c) out.at<cv::Vec3b>(y, x)[2 - c] = uchar(std::lround(std::clamp(planar[c * hw + i], 0.0f, 1.0f) * 255.0f));
    }
  return out;
}

// |render - truth| averaged over the channels, times 4 (an error of a quarter of the range
// saturates), in OpenCV's inferno colour map: black where the two agree.
cv::Mat ErrorMapToBgr8(const std::vector<float>& render, const std::vector<float>& truth, int width, int height) {
  cv::Mat error(height, width, CV_8UC1);
  const std::size_t hw = std::size_t(width) * height;
  for (std::size_t i = 0; i < hw; ++i) {
    const float e = (std::abs(render[i] - truth[i]) + std::abs(render[hw + i] - truth[hw + i]) +
                     std::abs(render[2 * hw + i] - truth[2 * hw + i])) * (4.0f / 3.0f);
    error.data[i] = uchar(std::lround(std::min(e, 1.0f) * 255.0f));
  }
  cv::Mat out;
  cv::applyColorMap(error, out, cv::COLORMAP_INFERNO);
  return out;
}

std::vector<int> HeldOutViews(const SplatOptions& options, const TrainingData& data) {
  std::vector<int> test;
  if (!options.test_views.empty()) {
    std::unordered_map<std::string, int> index;
    for (int i = 0; i < int(data.views.size()); ++i) index.emplace(data.views[i].name, i);
    std::vector<std::string> unknown;
    for (const std::string& name : options.test_views) {
      const auto it = index.find(name);
      if (it == index.end()) unknown.push_back(name);
      else if (std::find(test.begin(), test.end(), it->second) == test.end()) test.push_back(it->second);
    }
    MAVIS_CHECK_INPUT(unknown.empty(), "splat: test_views names {} view{} not in the data: {} ({} views, named like '{}')",
                      unknown.size(), unknown.size() == 1 ? "" : "s", fmt::join(unknown, ", "), data.views.size(),
                      data.views.empty() ? std::string() : data.views[0].name);
    std::sort(test.begin(), test.end());
    return test;
  }
  test = data.test;
  if (test.empty() && options.test_every > 0 && data.views.size() >= 2) {
    for (int i = 0; i < int(data.views.size()); i += options.test_every) test.push_back(i);
  }
  for (int i : test) MAVIS_CHECK_INPUT(i >= 0 && i < int(data.views.size()), "splat: test view index {} out of range", i);
  return test;
}

Gaussians InitGaussians(const TrainingData& data, int count, std::uint64_t seed) {
  std::vector<Eigen::Vector3f> pts = data.points;
  std::vector<Eigen::Vector3f> colors = data.colors;
  std::mt19937_64 rng(seed);
  if (pts.empty()) {
    MAVIS_CHECK_INPUT(!data.views.empty(), "splat: no views to place a random initialisation");
    const Eigen::Vector3d center = LookAt(data.views);
    double dist = 0;
    for (const auto& v : data.views) dist += (v.camera.cam_from_world * center).norm();
    const float radius = float(0.5 * dist / double(data.views.size()));
    std::uniform_real_distribution<float> u(-1.0f, 1.0f), c01(0.0f, 1.0f);
    while (int(pts.size()) < count) {
      const Eigen::Vector3f p(u(rng), u(rng), u(rng));
      if (p.squaredNorm() > 1.0f) continue;
      pts.push_back(center.cast<float>() + radius * p);
      colors.push_back(Eigen::Vector3f(c01(rng), c01(rng), c01(rng)));
    }
  }
  MAVIS_CHECK_INPUT(colors.empty() || colors.size() == pts.size(), "splat: {} colours for {} points", colors.size(), pts.size());
  const std::vector<float> d2 = NeighbourDistance2(pts);
  Gaussians m;
  m.Resize(pts.size());
  m.SetZero();
  for (std::size_t i = 0; i < pts.size(); ++i) {
    MAVIS_CHECK_INPUT(pts[i].allFinite(), "splat: initialisation point {} is not finite", i);
    const float log_scale = std::log(std::sqrt(d2[i]));
    for (int k = 0; k < 3; ++k) {
      m.means[3 * i + k] = pts[i][k];
      m.log_scales[3 * i + k] = log_scale;
      const float c = colors.empty() ? 0.5f : colors[i][k];
      m.sh_dc[3 * i + k] = float((c - 0.5) / sh::kC0);
    }
    m.rotations[4 * i] = 1.0f;
    m.opacities[i] = Logit(0.1f);
  }
  return m;
}

nlohmann::json EvaluateSplat(const Gaussians& model, const std::vector<const TrainingView*>& views, int sh_degree,
                             const std::array<double, 3>& background, const std::filesystem::path& render_dir,
                             const std::vector<Rigid3d>* cam_from_world) {
  MAVIS_CHECK_INPUT(!cam_from_world || cam_from_world->size() == views.size(), "splat eval: {} poses for {} views",
                    cam_from_world ? cam_from_world->size() : 0, views.size());
  nlohmann::json per_view = nlohmann::json::array();
  double psnr_sum = 0, ssim_sum = 0, masked_sum = 0, masked_ssim_sum = 0;
  int masked_views = 0;
  RasterState<float> state;
  SsimWorkspace<float> ws;
  std::vector<float> image, target;
  std::vector<unsigned char> mask;
  const float bg[3] = {float(background[0]), float(background[1]), float(background[2])};
  for (std::size_t vi = 0; vi < views.size(); ++vi) {
    const TrainingView* v = views[vi];
    const int w = v->camera.width, h = v->camera.height;
    image.resize(3 * std::size_t(w) * h);
    v->load_image(&target);
    RasterCamera camera = v->camera;
    if (cam_from_world) camera.cam_from_world = (*cam_from_world)[vi];
    RasterizeForward(model, camera, sh_degree, bg, &state, image.data());
    const double psnr = Psnr(image.data(), target.data(), w, h, 3);
    const double ssim = Ssim(image.data(), target.data(), w, h, 3, &ws);
    nlohmann::json entry = {{"view", v->name}, {"psnr", psnr}, {"ssim", ssim}};
    psnr_sum += psnr, ssim_sum += ssim;
    if (v->load_mask) {
      v->load_mask(&mask);
      const double masked = Psnr(image.data(), target.data(), w, h, 3, mask.data());
      const double masked_ssim = Ssim<float>(image.data(), target.data(), w, h, 3, &ws, nullptr, mask.data());
      if (std::isfinite(masked)) {
        entry["psnr_masked"] = masked, entry["ssim_masked"] = masked_ssim;
        masked_sum += masked, masked_ssim_sum += masked_ssim, ++masked_views;
      }
    }
    per_view.push_back(entry);
    if (!render_dir.empty()) {
      cv::Mat side;
      cv::hconcat(std::vector<cv::Mat>{RenderToBgr8(image, w, h), RenderToBgr8(target, w, h),
                                       ErrorMapToBgr8(image, target, w, h)},
                  side);
      WriteImage(render_dir / (v->name + ".png"), side);
    }
  }
  nlohmann::json out;
  const double n = std::max<std::size_t>(1, views.size());
  out["psnr"] = views.empty() ? nlohmann::json(nullptr) : nlohmann::json(psnr_sum / n);
  out["ssim"] = views.empty() ? nlohmann::json(nullptr) : nlohmann::json(ssim_sum / n);
  if (masked_views > 0) out["psnr_masked"] = masked_sum / masked_views, out["ssim_masked"] = masked_ssim_sum / masked_views;
  out["masked_views"] = masked_views;
  out["views"] = per_view;
  return out;
}

std::vector<Rigid3d> AlignTestPoses(const Gaussians& model, const std::vector<const TrainingView*>& views,
                                    const SplatOptions& options, double extent) {
  std::vector<Rigid3d> out;
  RasterState<float> state;
  SsimWorkspace<float> ws;
  Gaussians grads;
  std::vector<float> full, target, image, dl;
  const float bg[3] = {float(options.background[0]), float(options.background[1]), float(options.background[2])};
  for (const TrainingView* v : views) {
    const int factor = std::max(1, std::min({options.align_downscale, v->camera.width / 16, v->camera.height / 16}));
    RasterCamera camera = DownscaleCamera(v->camera, factor);
    v->load_image(&full);
    DownscaleImage(full, v->camera.width, v->camera.height, factor, &target);
    const std::size_t size = 3 * std::size_t(camera.width) * camera.height;
    image.resize(size), dl.resize(size);
    PoseAdam adam;
    Rigid3d best = camera.cam_from_world;
    float best_loss = std::numeric_limits<float>::infinity();
    for (int step = 0; step <= options.align_steps; ++step) {
      camera.cam_from_world = adam.correction * v->camera.cam_from_world;
      RasterizeForward(model, camera, options.sh_degree, bg, &state, image.data());
      const float loss = PhotometricLoss(image.data(), target.data(), camera.width, camera.height,
                                         float(options.lambda_dssim), &ws, dl.data());
      if (loss < best_loss) best_loss = loss, best = camera.cam_from_world;
      if (step == options.align_steps) break;
      grads.Resize(model.size());
      grads.SetZero();
      grads.sh_rest.clear();  // only the pose gradient is used
      float dl_dpose[6];
      RasterizeBackward(model, camera, dl.data(), &state, &grads, dl_dpose);
      // Linear decay to a tenth so the last steps settle.
      const double decay = 1.0 - 0.9 * step / std::max(1, options.align_steps - 1);
      adam.Step(dl_dpose, options.align_lr_translation * extent * decay, options.align_lr_rotation * decay);
    }
    out.push_back(best);
  }
  return out;
}

nlohmann::json TrainSplat(const SplatOptions& options, const TrainingData& data, const std::filesystem::path& out_dir) {
  options.Check();
  const auto start = std::chrono::steady_clock::now();
  MAVIS_CHECK_INPUT(!data.views.empty(), "splat: no training views (the data has no posed images)");
  // Split into training and held-out views.
  const std::vector<int> test = HeldOutViews(options, data);
  std::vector<int> train;
  for (int i = 0; i < int(data.views.size()); ++i)
    if (std::find(test.begin(), test.end(), i) == test.end()) train.push_back(i);
  MAVIS_CHECK_INPUT(!train.empty(), "splat: zero training views ({} views, all held out)", data.views.size());
  for (int i : train) data.views[i].camera.cam_from_world.IsFinite() ? void() : ThrowInput("splat: view '{}' has a non-finite pose", data.views[i].name);
  std::filesystem::create_directories(out_dir);
  const std::filesystem::path checkpoint_path = out_dir / "checkpoint.bin";
  const double extent = SceneExtent(data.views);

  Checkpoint state;
  std::mt19937_64 rng(options.seed);
  if (options.resume && std::filesystem::exists(checkpoint_path)) {
    state = ReadCheckpoint(checkpoint_path);
    for (int v : state.queue) {
      MAVIS_CHECK_INPUT(std::find(train.begin(), train.end(), v) != train.end(),
                        "{}: checkpoint's view queue names view {}, not a training view of these data ({} views)",
                        checkpoint_path.string(), v, data.views.size());
    }
    std::istringstream(state.rng) >> rng;
    spdlog::info("splat: resuming {} at iteration {} with {} Gaussians", checkpoint_path.string(), state.iteration, state.model.size());
  } else {
    if (options.resume) spdlog::warn("splat: --resume but no {}; starting from scratch", checkpoint_path.string());
    state.model = InitGaussians(data, options.random_init, options.seed);
    spdlog::info("splat: initialised from {}", InitDescription(options, data));
    state.adam.Reset(state.model.size());
    state.stats.Reset(state.model.size());
  }
  std::vector<PoseAdam> poses(data.views.size());
  if (options.optimize_poses && !state.poses.empty()) {
    MAVIS_CHECK_INPUT(state.poses.size() == poses.size() * PoseAdam::kValues, "{}: checkpoint has pose corrections for {} views, data has {}",
                      checkpoint_path.string(), state.poses.size() / PoseAdam::kValues, poses.size());
    for (std::size_t i = 0; i < poses.size(); ++i) poses[i].Load(&state.poses[i * PoseAdam::kValues]);
  }
  CheckFinite(state.model, "splat initialisation");

  // Bad input that would otherwise train silently into nothing.
  std::vector<float> full, target, image, dl;
  std::size_t black = 0, blind = 0;
  for (int i : train) {
    data.views[i].load_image(&target);
    const std::size_t expected = 3 * std::size_t(data.views[i].camera.width) * data.views[i].camera.height;
    MAVIS_CHECK_INPUT(target.size() == expected, "splat: view '{}' image has {} values, expected {}", data.views[i].name, target.size(), expected);
    if (*std::max_element(target.begin(), target.end()) < 1.0f / 255.0f) ++black;
    if (CountInFront(state.model, data.views[i].camera) == 0) ++blind;
  }
  if (black == train.size()) spdlog::warn("splat: every training image is black; the model will learn the background");
  else if (black > 0) spdlog::warn("splat: {} of {} training images are black", black, train.size());
  MAVIS_CHECK_INPUT(blind < train.size(),
                    "splat: no Gaussian lies in front of any of the {} training cameras (poses and points in different frames, or cameras facing away?)",
                    train.size());
  if (blind > 0) spdlog::warn("splat: {} of {} training cameras see no Gaussian at the start", blind, train.size());

  DensityOptions density;
  density.grad_threshold = options.densify_grad_threshold;
  density.percent_dense = options.percent_dense;
  density.min_opacity = options.min_opacity;
  density.max_gaussians = std::size_t(options.max_gaussians);
  const float bg[3] = {float(options.background[0]), float(options.background[1]), float(options.background[2])};
  RasterState<float> raster;
  SsimWorkspace<float> ssim_ws;
  Gaussians grads;
  const int last = options.halt_after > 0 ? std::min(options.iterations, state.iteration + options.halt_after) : options.iterations;
  Progress progress("splat train", options.iterations - state.iteration);
  double loss_ema = 0, psnr_ema = 0;
  std::vector<const TrainingView*> test_views;
  for (int i : test) test_views.push_back(&data.views[i]);
  const std::filesystem::path curve_path = out_dir / "curve.csv";
  TrainingCurve curve;
  if (options.resume) curve.Resume(curve_path, state.iteration);
  for (int it = state.iteration + 1; it <= last; ++it) {
    if (state.queue.empty()) {
      state.queue = train;
      std::shuffle(state.queue.begin(), state.queue.end(), rng);
    }
    const int view_index = state.queue.back();
    const TrainingView& view = data.views[view_index];
    state.queue.pop_back();
    const int factor = ResolutionFactor(options, it, view.camera.width, view.camera.height);
    RasterCamera camera = DownscaleCamera(view.camera, factor);
    const bool pose_step = options.optimize_poses && it >= options.pose_from;
    if (options.optimize_poses) camera.cam_from_world = poses[view_index].correction * view.camera.cam_from_world;
    const int w = camera.width, h = camera.height;
    const std::size_t size = 3 * std::size_t(w) * h;
    if (factor > 1) {
      view.load_image(&full);
      DownscaleImage(full, view.camera.width, view.camera.height, factor, &target);
    } else {
      view.load_image(&target);
    }
    image.resize(size), dl.resize(size);
    const int degree = std::min(options.sh_degree, (it - 1) / options.sh_degree_every);
    RasterizeForward(state.model, camera, degree, bg, &raster, image.data());
    const float loss = PhotometricLoss(image.data(), target.data(), w, h, float(options.lambda_dssim), &ssim_ws, dl.data());
    // Higher-order SH only every sh_rest_every iterations (and not at all at degree 0): the
    // other steps skip their gradient, its zeroing and their Adam update.
    // With batch_views > 1 the gradients of a batch's views add up (the backward accumulates),
    // so they are zeroed, and the SH-rest choice made, at a batch's first view.
    const int batch = options.batch_views;
    const bool batch_start = (it - 1) % batch == 0, batch_end = it % batch == 0 || it == last;
    if (batch_start) {
      const bool rest_step = degree > 0 && ((it - 1) / batch + 1) % options.sh_rest_every == 0;
      const std::size_t n = state.model.size();
      grads.ForEachGroup([&](std::vector<float>& g, int k) {
        if (&g == &grads.sh_rest && !rest_step) g.clear();
        else g.assign(n * k, 0.0f);
      });
    }
    float dl_dpose[6];
    RasterizeBackward(state.model, camera, dl.data(), &raster, &grads, pose_step ? dl_dpose : nullptr);
    if (pose_step) {  // learning rates decay exponentially to a tenth over the run
      const double decay = std::pow(0.1, double(it - 1) / std::max(1, options.iterations - 1));
      poses[view_index].Step(dl_dpose, options.lr_pose_translation * extent * decay, options.lr_pose_rotation * decay);
    }
    if (it <= options.densify_until) state.stats.Add(raster);
    const double t = double(it - 1) / std::max(1, options.iterations - 1);
    const double lr_pos = std::exp((1 - t) * std::log(options.lr_position) + t * std::log(options.lr_position_final)) * extent;
    if (batch_end) {
      const int views = (it - 1) % batch + 1;
      if (views > 1)
        grads.ForEachGroup([&](std::vector<float>& g, int) {
          for (float& x : g) x /= float(views);
        });
      state.adam.Step({lr_pos, options.lr_scale, options.lr_rotation, options.lr_opacity, options.lr_sh_dc, options.lr_sh_rest},
                      grads, &state.model);
    }
    // Not within densify_every of the end: what it adds would ship barely trained (on the last
    // iteration of a 2000-iteration real scene, ~11 k untrained Gaussians, -0.2 dB). Counted to
    // options.iterations, not to a halt, so a resumed run stays exact.
    if (it <= options.densify_until && it > options.densify_from && it % options.densify_every == 0 &&
        options.iterations - it >= options.densify_every) {
      const DensifyResult r = DensifyAndPrune(density, extent, options.opacity_reset_every > 0 && it > options.opacity_reset_every,
                                              &rng, &state.model, &state.adam, &state.stats);
      spdlog::debug("splat: iteration {}: cloned {} split {} pruned {} capped {} -> {} Gaussians", it, r.cloned, r.split,
                    r.pruned, r.capped, state.model.size());
    }
    // Not in the last third of a reset interval: a reset at (or near) the last iteration would
    // ship a transparent model (a 3000-iteration run evaluated at 8 dB held-out for this).
    if (options.opacity_reset_every > 0 && it <= options.densify_until && it % options.opacity_reset_every == 0 &&
        options.iterations - it >= options.opacity_reset_every / 3) {
      ResetOpacity(0.01f, &state.model, &state.adam);
    }
    state.iteration = it;
    const double psnr = Psnr(image.data(), target.data(), w, h, 3);
    const double a = it == 1 ? 1.0 : 0.05;
    loss_ema += a * (loss - loss_ema), psnr_ema += a * ((std::isfinite(psnr) ? psnr : 60.0) - psnr_ema);
    if (!std::isfinite(loss)) throw std::runtime_error(fmt::format("splat: loss became {} at iteration {}", loss, it));
    curve.Add(loss, std::isfinite(psnr) ? psnr : 60.0);
    // The final row waits for the final evaluation below.
    if (options.curve_every > 0 && it % options.curve_every == 0 && it < options.iterations) {
      const bool evaluate = options.curve_test_every > 0 && it % options.curve_test_every == 0 && !test_views.empty();
      curve.Row(it, state.model.size(),
                evaluate ? EvaluateSplat(state.model, test_views, degree, options.background, {}) : nlohmann::json());
    }
    progress.SetStatus(fmt::format("loss {:.4f} psnr {:.2f} gaussians {}", loss_ema, psnr_ema, state.model.size()));
    progress.Add();
    if ((options.checkpoint_every > 0 && it % options.checkpoint_every == 0) || it == last) {
      std::ostringstream out;
      out << rng;
      state.rng = out.str();
      state.poses.clear();
      if (options.optimize_poses) {
        state.poses.resize(poses.size() * PoseAdam::kValues);
        for (std::size_t i = 0; i < poses.size(); ++i) poses[i].Save(&state.poses[i * PoseAdam::kValues]);
      }
      WriteCheckpoint(checkpoint_path, state);
      if (options.curve_every > 0 && it < options.iterations) curve.Write(curve_path);
    }
  }
  progress.Finish();
  if (state.model.size() == 0) throw std::runtime_error("splat: training ended with zero Gaussians");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  WriteGaussiansPly(out_dir / "model.ply", state.model);

  nlohmann::json metrics;
  {
    std::filesystem::path render_dir;
    std::unique_ptr<StagingDir> staging;
    if (options.write_renders && !test_views.empty()) {
      staging = std::make_unique<StagingDir>(out_dir / "renders");
      render_dir = staging->path();
    }
    if (options.align_steps > 0 && !test_views.empty()) {
      // Both figures: as posed, and after aligning each test pose to the frozen model.
      const auto align_start = std::chrono::steady_clock::now();
      const std::vector<Rigid3d> aligned = AlignTestPoses(state.model, test_views, options, extent);
      nlohmann::json a = EvaluateSplat(state.model, test_views, options.sh_degree, options.background, render_dir, &aligned);
      metrics = EvaluateSplat(state.model, test_views, options.sh_degree, options.background, {});
      double shift = 0, turn = 0;
      for (std::size_t i = 0; i < test_views.size(); ++i) {
        const Rigid3d& before = test_views[i]->camera.cam_from_world;
        const double dt = (aligned[i].Inverse().translation - before.Inverse().translation).norm();
        const double dr = RotationAngleDeg(aligned[i].rotation, before.rotation);
        a["views"][i]["align_translation_m"] = dt, a["views"][i]["align_rotation_deg"] = dr;
        shift += dt / test_views.size(), turn += dr / test_views.size();
      }
      a["mean_translation_m"] = shift, a["mean_rotation_deg"] = turn;
      a["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - align_start).count();
      metrics["aligned"] = a;
    } else {
      metrics = EvaluateSplat(state.model, test_views, options.sh_degree, options.background, render_dir);
    }
    if (staging) staging->Commit();
  }
  if (options.optimize_poses) {
    double shift = 0, turn = 0;
    for (int i : train) {
      const Rigid3d& before = data.views[i].camera.cam_from_world;
      shift += ((poses[i].correction * before).Inverse().translation - before.Inverse().translation).norm() / train.size();
      turn += RotationAngleDeg(poses[i].correction.rotation, Eigen::Quaterniond::Identity()) / train.size();
    }
    metrics["pose_correction"] = {{"mean_translation_m", shift}, {"mean_rotation_deg", turn}};
  }
  if (options.curve_every > 0 && state.iteration >= options.iterations) {
    curve.Row(state.iteration, state.model.size(), metrics);
    curve.Write(curve_path);
  }
  if (test_views.empty()) spdlog::warn("splat: no held-out views; psnr and ssim are null");
  metrics["gaussians"] = state.model.size();
  metrics["iterations"] = state.iteration;
  metrics["seconds"] = seconds;
  metrics["test_views"] = test_views.size();
  metrics["train_views"] = train.size();
  metrics["peak_memory_mb"] = PeakMemoryMb();
  metrics["scene_extent"] = extent;
  metrics["init_points"] = InitDescription(options, data);
  metrics["complete"] = state.iteration >= options.iterations;
  metrics["options"] = options;
  WriteFileAtomic(out_dir / "metrics.json", metrics.dump(2));
  return metrics;
}

}  // namespace mavis
