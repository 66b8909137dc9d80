#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include <gtest/gtest.h>

#include "datasets/materials.h"

namespace mavis {
namespace {

// A fronto-parallel view of a textured surface at `gsd` metres per pixel, tiling the texture
// the way the renderer's repeat mode does: what a camera sees of a column face at ~2 m.
cv::Mat View(const Material& m, double gsd, cv::Size size, double u0, double v0) {
  const double px_per_view_px = gsd / m.metres_per_texture * m.texture.rows;
  cv::Mat map_x(size, CV_32F), map_y(size, CV_32F);
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      map_x.at<float>(y, x) = static_cast<float>(std::fmod(u0 * m.texture.cols + x * px_per_view_px, m.texture.cols));
      map_y.at<float>(y, x) = static_cast<float>(std::fmod(v0 * m.texture.rows + y * px_per_view_px, m.texture.rows));
    }
  }
  // Pre-blur to the view's resolution so the resampling does not alias.
  cv::Mat src;
  cv::GaussianBlur(m.texture, src, cv::Size(0, 0), std::max(0.5, 0.5 * px_per_view_px));
  cv::Mat out;
  cv::remap(src, out, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_WRAP);
  return out;
}

int SiftCount(const cv::Mat& bgr) {
  cv::Mat gray;
  cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
  std::vector<cv::KeyPoint> keypoints;
  cv::SIFT::create()->detect(gray, keypoints);
  return static_cast<int>(keypoints.size());
}

TEST(Materials, ColumnViewAt2mHasAtLeast500SiftFeatures) {
  const Material column = MakeMaterial(MaterialKind::kColumn, "column_12", 1024, 12, "C-12");
  // 640 px across a 70 degree field at 2 m is ~4.4 mm/px; 3 mm/px is a closer, narrower lens.
  for (const double gsd : {0.003, 0.0044}) {
    const int n = SiftCount(View(column, gsd, {640, 480}, 0.05, 0.1));
    EXPECT_GE(n, 500) << "gsd " << gsd;
  }
}

TEST(Materials, TexturePoorWallHasFewFeaturesAndPaintedWallMany) {
  const Material white = MakeMaterial(MaterialKind::kWhiteWall, "white_wall", 1024, 3);
  const Material painted = MakeMaterial(MaterialKind::kPaintedWall, "painted_wall", 1024, 3);
  const Material concrete = MakeMaterial(MaterialKind::kConcrete, "concrete", 1024, 3);
  const int w = SiftCount(View(white, 0.003, {640, 480}, 0, 0));
  EXPECT_LT(w, 100);
  EXPECT_GT(SiftCount(View(painted, 0.003, {640, 480}, 0, 0)), 2 * w);
  EXPECT_GE(SiftCount(View(concrete, 0.003, {640, 480}, 0, 0)), 500);
}

TEST(Materials, TilesWrapWithoutASeam) {
  for (const MaterialKind kind : {MaterialKind::kConcrete, MaterialKind::kFloor, MaterialKind::kBrick}) {
    const Material m = MakeMaterial(kind, "m", 256, 5);
    cv::Mat gray;
    cv::cvtColor(m.texture, gray, cv::COLOR_BGR2GRAY);
    gray.convertTo(gray, CV_32F);
    // The step across the wrap edge is no larger than typical steps inside the tile.
    const double seam = cv::norm(gray.col(0), gray.col(gray.cols - 1), cv::NORM_L1) / gray.rows;
    double inner = 0;
    for (int c = 1; c < gray.cols; ++c) inner += cv::norm(gray.col(c), gray.col(c - 1), cv::NORM_L1) / gray.rows;
    inner /= gray.cols - 1;
    EXPECT_LT(seam, 2.5 * inner);
  }
}

TEST(Materials, SameSeedSamePixels) {
  const Material a = MakeMaterial(MaterialKind::kPaintedWall, "p", 256, 9);
  const Material b = MakeMaterial(MaterialKind::kPaintedWall, "p", 256, 9);
  const Material c = MakeMaterial(MaterialKind::kPaintedWall, "p", 256, 10);
  EXPECT_EQ(cv::norm(a.texture, b.texture, cv::NORM_INF), 0);
  EXPECT_GT(cv::norm(a.texture, c.texture, cv::NORM_L1), 0);
  EXPECT_EQ(a.texture.type(), CV_8UC3);
  EXPECT_EQ(a.texture.rows, 256);
}

}  // namespace
}  // namespace mavis
