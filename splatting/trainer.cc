#include "splatting/trainer.h"

#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <numeric>
#include <random>
#include <sstream>
#include <unordered_map>

#include <Eigen/Eigenvalues>
#include <fmt/format.h>
#include <opencv2/core.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/log.h"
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
  for (double c : background) MAVIS_CHECK_INPUT(c >= 0 && c <= 1, "splat options: background values must be in [0, 1], got {}", c);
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
constexpr std::uint32_t kCheckpointVersion = 1;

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
  auto key = [&](int x, int y, int z) { return (std::int64_t(x) * 73856093) ^ (std::int64_t(y) * 19349663) ^ (std::int64_t(z) * 83492791); };
  std::unordered_map<std::int64_t, std::vector<std::uint32_t>> grid;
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

struct Checkpoint {
  int iteration = 0;
  Gaussians model;
  Adam adam;
  DensityStats stats;
  std::string rng;
  std::vector<int> queue;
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
  WriteFileAtomic(path, out);
}

class Reader {
 public:
  Reader(std::string data, std::filesystem::path path) : data_(std::move(data)), path_(std::move(path)) {}
  void Bytes(void* p, std::size_t n) {
    MAVIS_CHECK_INPUT(pos_ + n <= data_.size(), "{}: truncated checkpoint", path_.string());
    std::memcpy(p, data_.data() + pos_, n);
    pos_ += n;
  }
  template <typename T>
  void Vector(std::vector<T>* v) {
    std::uint64_t n = 0;
    Bytes(&n, sizeof(n));
    MAVIS_CHECK_INPUT(n * sizeof(T) <= data_.size() - pos_, "{}: truncated checkpoint", path_.string());
    v->resize(n);
    Bytes(v->data(), n * sizeof(T));
  }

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
  MAVIS_CHECK_INPUT(version == kCheckpointVersion, "{}: checkpoint version {} (expected {})", path.string(), version, kCheckpointVersion);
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
  const std::size_t n = c.model.size();
  bool consistent = c.adam.m.size() == n && c.adam.v.size() == n && c.stats.count.size() == n;
  c.model.ForEachGroup([&](const std::vector<float>& v, int k) { consistent = consistent && v.size() == n * k; });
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

double PeakMemoryMb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;
}

cv::Mat ToBgr8(const std::vector<float>& planar, int width, int height) {
  cv::Mat out(height, width, CV_8UC3);
  const std::size_t hw = std::size_t(width) * height;
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const std::size_t i = std::size_t(y) * width + x;
      for (int c = 0; c < 3; ++c) {
        out.at<cv::Vec3b>(y, x)[2 - c] = cv::saturate_cast<uchar>(std::lround(std::clamp(planar[c * hw + i], 0.0f, 1.0f) * 255.0f));
      }
    }
  return out;
}

}  // namespace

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
                             const std::array<double, 3>& background, const std::filesystem::path& render_dir) {
  nlohmann::json per_view = nlohmann::json::array();
  double psnr_sum = 0, ssim_sum = 0, masked_sum = 0, masked_ssim_sum = 0;
  int masked_views = 0;
  RasterState<float> state;
  SsimWorkspace<float> ws;
  std::vector<float> image, target;
  std::vector<unsigned char> mask;
  const float bg[3] = {float(background[0]), float(background[1]), float(background[2])};
  for (const TrainingView* v : views) {
    const int w = v->camera.width, h = v->camera.height;
    image.resize(3 * std::size_t(w) * h);
    v->load_image(&target);
    RasterizeForward(model, v->camera, sh_degree, bg, &state, image.data());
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
      cv::hconcat(ToBgr8(image, w, h), ToBgr8(target, w, h), side);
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

nlohmann::json TrainSplat(const SplatOptions& options, const TrainingData& data, const std::filesystem::path& out_dir) {
  options.Check();
  const auto start = std::chrono::steady_clock::now();
  MAVIS_CHECK_INPUT(!data.views.empty(), "splat: no training views (the data has no posed images)");
  // Split into training and held-out views.
  std::vector<int> train, test = data.test;
  if (test.empty() && options.test_every > 0 && data.views.size() >= 2) {
    for (int i = 0; i < int(data.views.size()); i += options.test_every) test.push_back(i);
  }
  for (int i : test) MAVIS_CHECK_INPUT(i >= 0 && i < int(data.views.size()), "splat: test view index {} out of range", i);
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
    std::istringstream(state.rng) >> rng;
    spdlog::info("splat: resuming {} at iteration {} with {} Gaussians", checkpoint_path.string(), state.iteration, state.model.size());
  } else {
    if (options.resume) spdlog::warn("splat: --resume but no {}; starting from scratch", checkpoint_path.string());
    state.model = InitGaussians(data, options.random_init, options.seed);
    state.adam.Reset(state.model.size());
    state.stats.Reset(state.model.size());
  }
  CheckFinite(state.model, "splat initialisation");

  // Bad input that would otherwise train silently into nothing.
  std::vector<float> target, image, dl;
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
  for (int it = state.iteration + 1; it <= last; ++it) {
    if (state.queue.empty()) {
      state.queue = train;
      std::shuffle(state.queue.begin(), state.queue.end(), rng);
    }
    const TrainingView& view = data.views[state.queue.back()];
    state.queue.pop_back();
    const int w = view.camera.width, h = view.camera.height;
    const std::size_t size = 3 * std::size_t(w) * h;
    view.load_image(&target);
    image.resize(size), dl.resize(size);
    const int degree = std::min(options.sh_degree, (it - 1) / options.sh_degree_every);
    RasterizeForward(state.model, view.camera, degree, bg, &raster, image.data());
    const float loss = PhotometricLoss(image.data(), target.data(), w, h, float(options.lambda_dssim), &ssim_ws, dl.data());
    grads.Resize(state.model.size());
    grads.SetZero();
    RasterizeBackward(state.model, view.camera, dl.data(), &raster, &grads);
    if (it <= options.densify_until) state.stats.Add(raster);
    const double t = double(it - 1) / std::max(1, options.iterations - 1);
    const double lr_pos = std::exp((1 - t) * std::log(options.lr_position) + t * std::log(options.lr_position_final)) * extent;
    state.adam.Step({lr_pos, options.lr_scale, options.lr_rotation, options.lr_opacity, options.lr_sh_dc, options.lr_sh_rest},
                    grads, &state.model);
    if (it <= options.densify_until && it > options.densify_from && it % options.densify_every == 0) {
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
    progress.SetStatus(fmt::format("loss {:.4f} psnr {:.2f} gaussians {}", loss_ema, psnr_ema, state.model.size()));
    progress.Add();
    if ((options.checkpoint_every > 0 && it % options.checkpoint_every == 0) || it == last) {
      std::ostringstream out;
      out << rng;
      state.rng = out.str();
      WriteCheckpoint(checkpoint_path, state);
    }
  }
  progress.Finish();
  if (state.model.size() == 0) throw std::runtime_error("splat: training ended with zero Gaussians");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  WriteGaussiansPly(out_dir / "model.ply", state.model);

  std::vector<const TrainingView*> test_views;
  for (int i : test) test_views.push_back(&data.views[i]);
  nlohmann::json metrics;
  {
    std::filesystem::path render_dir;
    std::unique_ptr<StagingDir> staging;
    if (options.write_renders && !test_views.empty()) {
      staging = std::make_unique<StagingDir>(out_dir / "renders");
      render_dir = staging->path();
    }
    metrics = EvaluateSplat(state.model, test_views, options.sh_degree, options.background, render_dir);
    if (staging) staging->Commit();
  }
  if (test_views.empty()) spdlog::warn("splat: no held-out views; psnr and ssim are null");
  metrics["gaussians"] = state.model.size();
  metrics["iterations"] = state.iteration;
  metrics["seconds"] = seconds;
  metrics["test_views"] = test_views.size();
  metrics["train_views"] = train.size();
  metrics["peak_memory_mb"] = PeakMemoryMb();
  metrics["scene_extent"] = extent;
  metrics["complete"] = state.iteration >= options.iterations;
  metrics["options"] = options;
  WriteFileAtomic(out_dir / "metrics.json", metrics.dump(2));
  return metrics;
}

}  // namespace mavis
