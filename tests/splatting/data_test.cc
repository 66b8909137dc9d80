#include "splatting/data.h"

#include <algorithm>
#include <filesystem>
#include <fstream>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/camera.h"
#include "core/image.h"
#include "datasets/capture_log.h"
#include "splatting/loss.h"
#include "tests/splatting/test_scene.h"

namespace mavis {
namespace {

cv::Mat ToBgr8(const std::vector<float>& planar, int w, int h) {
  cv::Mat out(h, w, CV_8UC3);
  const std::size_t hw = std::size_t(w) * h;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c)
        out.at<cv::Vec3b>(y, x)[2 - c] = cv::saturate_cast<uchar>(255.0f * planar[c * hw + std::size_t(y) * w + x] + 0.5f);
  return out;
}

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
      cv::remap(ToBgr8(image, w, h), distorted, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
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

}  // namespace
}  // namespace mavis
