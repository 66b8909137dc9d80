// Guided matching on a column with the same texture on every quarter (the sites' square
// columns): wide-baseline pairs must not lock onto the symmetric ghost pose.
#include <gtest/gtest.h>

#include <algorithm>

#include "recon/features.h"
#include "recon/matching.h"
#include "recon/synthetic.h"

namespace mavis {
namespace {

// Regression of the session-1 failure on rendered captures: views 48° apart on the orbit of
// a 4-fold symmetric column matched face to face; RANSAC found a consensus for a relative
// pose 90° from the true one inside the loose Sampson band, and those tracks dragged bundle
// adjustment off every prior.
TEST(GuidedMatching, SymmetricColumnGhostPoseIsRejected) {
  SyntheticSceneOptions o;
  o.camera = Camera::OpenCV(480, 360, 330, 330, 239.5, 179.5, -0.08, 0.015, 4e-4, -3e-4);
  o.orbit_radius = 2.2;
  o.column_radius = 0.7;
  o.column_height = 3.0;
  o.rings = 1;
  o.ring_bottom = 1.5;
  o.cameras_per_ring = 15;  // 24° steps
  o.texture_repeats = 4;
  o.floor = false;
  Reconstruction rec;
  rec.camera = o.camera;
  std::vector<cv::Mat> descriptors;
  FeatureOptions features;
  features.max_features = 2000;
  for (int index : {0, 1, 2}) {
    RefineImage im;
    im.cam_from_world = SyntheticOrbitPose(o, index);
    im.prior_cam_from_world = im.cam_from_world;
    FrameFeatures f = ExtractFeatures(features, RenderSyntheticColumn(o, im.cam_from_world));
    im.keypoints = std::move(f.keypoints);
    descriptors.push_back(f.descriptors);
    rec.images.push_back(std::move(im));
  }
  UndistortKeypoints(rec);
  MatchingOptions options;
  options.scene_depth = kDefaultSceneDepth;
  const PairTolerance tolerance = PairToleranceFromPriors(options, rec.camera, 0.05, 1.0);
  // Share of a pair's matches that the true poses explain to within 2 px.
  auto consistent = [&](const PairMatches& m) {
    const Eigen::Matrix3d e = EssentialFromPoses(rec.images[m.image1].cam_from_world, rec.images[m.image2].cam_from_world);
    int good = 0;
    for (const auto& [a, b] : m.matches) {
      good += SampsonDistance(e, rec.images[m.image1].rays[a], rec.images[m.image2].rays[b]) * 330.0 < 2.0;
    }
    return m.matches.empty() ? 1.0 : static_cast<double>(good) / m.matches.size();
  };

  // Without the relative-pose check (tolerances of 360°) RANSAC settles on a pose far from the
  // truth and a third of its "inliers" are ghosts: the scene does reproduce the failure.
  PairTolerance loose = tolerance;
  loose.rotation_deg = 360.0;
  loose.position_m = 1e9;
  const PairMatches ghost = MatchPair(options, rec, 0, 2, descriptors[0], descriptors[2], loose);
  std::printf("unchecked 0-2: %zu matches, %.0f%% consistent, rotation %.1f deg off\n", ghost.matches.size(),
              100 * consistent(ghost), ghost.rotation_deviation_deg);
  EXPECT_GT(ghost.rotation_deviation_deg, 20.0);
  EXPECT_LT(consistent(ghost), 0.9);

  const PairMatches wide = MatchPair(options, rec, 0, 2, descriptors[0], descriptors[2], tolerance);
  std::printf("checked 0-2: %zu matches, conflict %d, rotation %.1f deg off\n", wide.matches.size(),
              wide.prior_conflict, wide.rotation_deviation_deg);
  EXPECT_TRUE(wide.prior_conflict);
  EXPECT_GT(consistent(wide), 0.95);
  // The neighbours 24° apart still match, consistently with the truth.
  const PairMatches near = MatchPair(options, rec, 0, 1, descriptors[0], descriptors[1], tolerance);
  EXPECT_FALSE(near.prior_conflict);
  EXPECT_GT(near.matches.size(), 50u);
  EXPECT_GT(consistent(near), 0.95);
}

TEST(SceneDepth, FromSparsePointsElseFromConvergingOpticalAxesElseTheDefault) {
  SyntheticSceneOptions o;
  o.position_noise = 0;
  o.rotation_noise_deg = 0;
  const SyntheticScene scene = MakeSyntheticScene(o);
  // The orbit looks at the column's axis, 3 m away.
  SceneDepth depth = EstimateSceneDepth(scene.reconstruction, {}, 70.0);
  EXPECT_EQ(depth.source, "optical axes");
  EXPECT_NEAR(depth.depth, o.orbit_radius, 0.3);
  EXPECT_GT(depth.frames, 100);
  // The points in view, near face and far face alike (there is no occlusion test), and the floor.
  depth = EstimateSceneDepth(scene.reconstruction, scene.true_points, 70.0);
  EXPECT_EQ(depth.source, "sparse points");
  EXPECT_NEAR(depth.depth, o.orbit_radius, 0.5);
  // Cameras in a row facing a wall: parallel axes meet nowhere.
  Reconstruction row;
  row.camera = o.camera;
  for (int i = 0; i < 6; ++i) {
    RefineImage im;
    im.cam_from_world = Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(-0.3 * i, 0, 0));
    row.images.push_back(im);
  }
  depth = EstimateSceneDepth(row, {}, 70.0);
  EXPECT_EQ(depth.source, "default");
  EXPECT_EQ(depth.depth, kDefaultSceneDepth);
}

}  // namespace
}  // namespace mavis
