#include "splatting/data.h"

#include <algorithm>
#include <filesystem>
#include <fstream>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "capture/lidar.h"
#include "core/camera.h"
#include "core/fs.h"
#include "core/image.h"
#include "datasets/capture_log.h"
#include "splatting/loss.h"
#include "tests/splatting/test_scene.h"

namespace mavis {
namespace {

// A capture log whose images went through an OpenCV lens: loading must undo the distortion.
TEST(LoadTrainingData, CaptureLogIsUndistortedCachedAndSplit) {
  const auto root = std::filesystem::temp_directory_path() / "mavis_splatting_test" / "data";
  std::filesystem::remove_all(root);
  const int w = 96, h = 72;
  const Camera camera = Camera::OpenCV(w, h, 80, 80, w / 2.0 - 0.5, h / 2.0 - 0.5, -0.12, 0.02, 0.001, -0.001);
  Gaussians truth = testing::RandomGaussians<float>(120, 4, 0.7, 0.12, 0.0);
  for (float& o : truth.opacities) o = 2.0f;
  std::vector<std::vector<float>> pinhole;
  {
    CaptureLogWriter writer(root / "log");
    for (int i = 0; i < 9; ++i) {
      CaptureFrame f;
      f.id = i;
      f.timestamp = 0.1 * i;
      f.instance = 4;
      RasterCamera rc = testing::TestCamera(w, h, 80);
      rc.cam_from_world = testing::OrbitCamFromWorld(0.5 * i, 3.0, 0.3);
      f.world_from_cam = rc.cam_from_world.Inverse();
      std::vector<float> image(3 * w * h);
      RasterState<float> state;
      const float bg[3] = {0.1f, 0.1f, 0.1f};
      RasterizeForward(truth, rc, 0, bg, &state, image.data());
      pinhole.push_back(image);
      // Distort: each recorded pixel shows the pinhole pixel of its undistorted ray.
      cv::Mat map_x(h, w, CV_32F), map_y(h, w, CV_32F);
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
          const Eigen::Vector3d ray = camera.CamFromImg(Eigen::Vector2d(x, y));
          map_x.at<float>(y, x) = float(camera.fx() * ray.x() + camera.cx());
          map_y.at<float>(y, x) = float(camera.fy() * ray.y() + camera.cy());
        }
      cv::Mat distorted;
      cv::remap(RenderToBgr8(image, w, h), distorted, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
      writer.AddFrame(f, distorted);
    }
    CaptureLog meta;
    meta.camera = camera;
    meta.source = "test";
    writer.Finish(meta);
  }
  SplatDataOptions o;
  o.data = root / "log";
  o.cache_dir = root / "cache";
  const TrainingData data = LoadTrainingData(o);
  ASSERT_EQ(data.views.size(), 9u);
  EXPECT_EQ(data.views[0].camera.width, w);
  std::vector<float> image, again;
  // The undistorted image matches the pinhole render away from the border (8-bit and two
  // bilinear resamplings apart).
  data.views[3].load_image(&image);
  std::vector<unsigned char> inner(std::size_t(w) * h, 0);
  for (int y = 8; y < h - 8; ++y)
    for (int x = 8; x < w - 8; ++x) inner[std::size_t(y) * w + x] = 1;
  EXPECT_GT(Psnr(image.data(), pinhole[3].data(), w, h, 3, inner.data()), 30.0);
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(o.cache_dir), std::filesystem::directory_iterator{}), 1);
  data.views[3].load_image(&again);
  EXPECT_EQ(image, again);  // from the cache, bit for bit

  // Without masks/, a capture log with --instance takes its mask from the simulator's
  // ground-truth instance image (gt/<id>_instance.png, id + 1).
  std::filesystem::create_directories(root / "log" / "gt");
  cv::Mat ids(h, w, CV_16U, cv::Scalar(0));
  cv::rectangle(ids, cv::Rect(10, 10, 30, 20), cv::Scalar(5), -1);
  for (int i = 0; i < 9; ++i) WriteImage(root / "log" / "gt" / fmt::format("{:06d}_instance.png", i), ids);
  o.instance = 4;
  const TrainingData gt_masked = LoadTrainingData(o);
  o.instance = -1;
  ASSERT_TRUE(bool(gt_masked.views[2].load_mask));
  std::vector<unsigned char> gt_mask;
  gt_masked.views[2].load_mask(&gt_mask);
  EXPECT_EQ(std::count(gt_mask.begin(), gt_mask.end(), 1), 30 * 20);
  EXPECT_FALSE(bool(data.views[2].load_mask));  // no --instance: no mask

  // Instance masks from LOG/masks/<stem>.png give masked metrics.
  std::filesystem::create_directories(root / "log" / "masks");
  cv::Mat mask(h, w, CV_8U, cv::Scalar(0));
  cv::circle(mask, cv::Point(w / 2, h / 2), 20, cv::Scalar(255), -1);
  for (const auto& entry : std::filesystem::directory_iterator(root / "log" / "frames")) {
    WriteImage(root / "log" / "masks" / (entry.path().stem().string() + ".png"), mask);
  }
  const TrainingData masked = LoadTrainingData(o);
  ASSERT_TRUE(bool(masked.views[0].load_mask));
  const nlohmann::json m = EvaluateSplat(truth, {&masked.views[1]}, 0, {0.1, 0.1, 0.1}, {});
  EXPECT_EQ(m["masked_views"], 1);
  EXPECT_GT(double(m["psnr_masked"]), 25.0) << m.dump(2);
  EXPECT_GT(double(m["ssim_masked"]), 0.8) << m.dump(2);

  // A refine view set: its split and poses.
  const CaptureLog log = ReadCaptureLog(root / "log");
  nlohmann::json views = {{"log", (root / "log").string()},
                          {"camera", {{"model", CameraModelName(camera.model)}, {"width", w}, {"height", h}, {"params", camera.params}}},
                          {"train", nlohmann::json::array()}, {"test", nlohmann::json::array()}};
  for (const CaptureFrame& f : log.frames) {
    const Rigid3d& p = f.world_from_cam;
    const nlohmann::json pose = {p.translation.x(), p.translation.y(), p.translation.z(), p.rotation.x(), p.rotation.y(), p.rotation.z(), p.rotation.w()};
    views[f.id % 4 == 1 ? "test" : "train"].push_back({{"frame", f.id}, {"image", f.image}, {"world_from_cam", pose}});
  }
  std::filesystem::create_directories(root / "refine" / "views");
  std::ofstream(root / "refine" / "views" / "7.json") << views.dump();
  o.data = root / "refine" / "views" / "7.json";
  const TrainingData set = LoadTrainingData(o);
  ASSERT_EQ(set.views.size(), 9u);
  EXPECT_EQ(set.test, (std::vector<int>{1, 5}));
  EXPECT_TRUE(set.views[5].camera.cam_from_world.translation.isApprox(data.views[5].camera.cam_from_world.translation));
  o.data = root / "log";

  // Downscaled: half the size, intrinsics scaled about pixel centres.
  o.downscale = 2;
  const TrainingData half = LoadTrainingData(o);
  EXPECT_EQ(half.views[0].camera.width, w / 2);
  EXPECT_DOUBLE_EQ(half.views[0].camera.fx, 40.0);
  half.views[0].load_image(&image);
  EXPECT_EQ(image.size(), std::size_t(3 * (w / 2) * (h / 2)));
}

// A capture log without points initialises from its LiDAR scans (through rig.json and the camera
// poses), keeping what the views see; without scans, from its sparse.ply.
TEST(LoadTrainingData, CaptureLogInitialisesFromItsLidarScansElseItsSparsePoints) {
  const auto root = std::filesystem::temp_directory_path() / "mavis_splatting_test" / "lidar";
  std::filesystem::remove_all(root);
  const int w = 32, h = 24;
  const Rigid3d body_from_cam(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ())), Eigen::Vector3d(0.1, 0, 0));
  const Rigid3d body_from_lidar(Eigen::Quaterniond(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX())), Eigen::Vector3d(0, 0, 0.08));
  // Seen by the cameras (around the origin), and one above them that no view sees.
  // Off the 2 cm voxel boundaries, so rounding cannot split a point's six scans.
  const std::vector<Eigen::Vector3d> seen = {{0.01, 0.01, 0.01}, {0.31, -0.19, 0.11}, {-0.25, 0.31, -0.09}, {0.11, 0.41, 0.21}};
  const Eigen::Vector3d unseen(0, 0, 40);
  auto write_log = [&](const std::filesystem::path& dir, bool lidar) {
    CaptureLogWriter writer(dir);
    std::filesystem::create_directories(writer.staging_dir() / "lidar");
    CaptureLog meta;
    for (int i = 0; i < 6; ++i) {
      CaptureFrame f;
      f.id = i, f.timestamp = 0.5 * i;
      f.world_from_cam = testing::OrbitCamFromWorld(1.0 * i, 3.0, 0.3).Inverse();
      writer.AddFrame(f, cv::Mat(h, w, CV_8UC3, cv::Scalar(40, 80, 120)));
      if (!lidar) continue;
      LidarFrame scan;  // one point of each target, at this frame's time
      scan.start_time = scan.end_time = f.timestamp;
      const Rigid3d lidar_from_world = (f.world_from_cam * body_from_cam.Inverse() * body_from_lidar).Inverse();
      for (const Eigen::Vector3d& p : seen) scan.points.push_back((lidar_from_world * p).cast<float>());
      scan.points.push_back((lidar_from_world * unseen).cast<float>());
      scan.times.assign(scan.points.size(), f.timestamp);
      scan.labels.assign(scan.points.size(), 0);
      scan.instances.assign(scan.points.size(), -1);
      meta.lidar.push_back(fmt::format("lidar/{:06d}.ply", i));
      WriteLidarFrame(writer.staging_dir() / meta.lidar.back(), scan);
    }
    auto pose = [](const Rigid3d& p) {
      return nlohmann::json{{"qw", p.rotation.w()}, {"qx", p.rotation.x()}, {"qy", p.rotation.y()}, {"qz", p.rotation.z()},
                            {"tx", p.translation.x()}, {"ty", p.translation.y()}, {"tz", p.translation.z()}};
    };
    WriteFileAtomic(writer.staging_dir() / "rig.json",
                    nlohmann::json{{"body_from_cam", pose(body_from_cam)}, {"body_from_lidar", pose(body_from_lidar)}}.dump());
    meta.camera = Camera::Pinhole(w, h, 30, 30, w / 2.0 - 0.5, h / 2.0 - 0.5);
    if (!lidar) meta.sparse_points = {{Eigen::Vector3d(0.1, 0.2, 0.3), {255, 0, 0}, -1.0}};
    writer.Finish(meta);
  };
  write_log(root / "lidar_log", true);
  SplatDataOptions o;
  o.data = root / "lidar_log";
  o.cache_dir = root / "cache";
  const TrainingData data = LoadTrainingData(o);
  ASSERT_EQ(data.points.size(), seen.size()) << data.points_source;  // six scans of each point, one voxel each
  for (const Eigen::Vector3d& p : seen) {
    const bool found = std::any_of(data.points.begin(), data.points.end(),
                                   [&](const Eigen::Vector3f& q) { return (q.cast<double>() - p).norm() < 1e-5; });
    EXPECT_TRUE(found) << p.transpose();
  }
  EXPECT_NE(data.points_source.find("LiDAR"), std::string::npos) << data.points_source;
  o.lidar_points = 2;  // coarser voxels until at most two remain
  const TrainingData few = LoadTrainingData(o);
  EXPECT_LE(few.points.size(), 2u);
  EXPECT_GE(few.points.size(), 1u);
  o.lidar_points = 0;  // none: what render and eval ask for (a trained model needs no initial points)
  EXPECT_TRUE(LoadTrainingData(o).points.empty());
  o.lidar_points = 100000;

  write_log(root / "sparse_log", false);
  o.data = root / "sparse_log";
  const TrainingData sparse = LoadTrainingData(o);
  ASSERT_EQ(sparse.points.size(), 1u);
  EXPECT_TRUE(sparse.points[0].isApprox(Eigen::Vector3f(0.1f, 0.2f, 0.3f)));
  ASSERT_EQ(sparse.colors.size(), 1u);
  EXPECT_FLOAT_EQ(sparse.colors[0].x(), 1.0f);
  EXPECT_NE(sparse.points_source.find("sparse.ply"), std::string::npos) << sparse.points_source;
}

}  // namespace
}  // namespace mavis
