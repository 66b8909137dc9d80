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

// Poses of a two-ring orbit with `per_ring` cameras per ring (true poses; no keypoints).
Reconstruction OrbitPoses(int per_ring) {
  SyntheticSceneOptions o;
  o.rings = 2;
  o.cameras_per_ring = per_ring;
  Reconstruction rec;
  rec.camera = o.camera;
  for (int i = 0; i < o.rings * per_ring; ++i) {
    RefineImage im;
    im.frame_id = i;
    im.cam_from_world = SyntheticOrbitPose(o, i);
    im.prior_cam_from_world = im.cam_from_world;
    rec.images.push_back(im);
  }
  return rec;
}

// The 906-frame orbit got 11 713 candidate pairs, most to the nearest frames: pairs
// must stay within max_pairs_per_image per image at any frame rate, and reach out to
// neighbours with parallax (along the orbit and to the other ring), not only the next frames.
TEST(PairSelection, BoundedPerImageSpreadOverBaselinesAndLinearInTheFrames) {
  MatchingOptions options;
  options.scene_depth = 3.0;  // the orbit radius
  std::vector<double> per_image, median_baseline, cross_ring;
  for (int per_ring : {40, 400}) {
    const Reconstruction rec = OrbitPoses(per_ring);
    const auto pairs = SelectPairs(options, rec);
    const int n = static_cast<int>(rec.images.size());
    ASSERT_FALSE(pairs.empty());
    EXPECT_LE(static_cast<int>(pairs.size()), PartnersPerImage(options, n) * n);
    std::vector<int> degree(n, 0);
    std::vector<double> baselines;
    int across = 0;
    for (const auto& [a, b] : pairs) {
      ASSERT_LT(a, b);
      ++degree[a], ++degree[b];
      baselines.push_back((rec.Centre(a) - rec.Centre(b)).norm());
      across += (a < per_ring) != (b < per_ring);
    }
    EXPECT_GE(*std::min_element(degree.begin(), degree.end()), 1) << "an image without a partner";
    std::sort(baselines.begin(), baselines.end());
    per_image.push_back(static_cast<double>(pairs.size()) / n);
    median_baseline.push_back(baselines[baselines.size() / 2]);
    cross_ring.push_back(static_cast<double>(across) / pairs.size());
    std::printf("%d frames: %zu pairs (%.2f per frame), median baseline %.3f m, %.0f%% across the rings\n", n,
                pairs.size(), per_image.back(), median_baseline.back(), 100 * cross_ring.back());
  }
  // Ten times the frames: the small capture spends the pair budget (19 partners each), the
  // large one gets the minimum (4), partners still as far away (the nearest frame of the dense
  // orbit is 4.7 cm off; the target parallax, 8°, is 0.42 m at 3 m).
  EXPECT_EQ(PartnersPerImage(options, 80), 19);
  EXPECT_EQ(PartnersPerImage(options, 800), options.min_pairs_per_image);
  EXPECT_LE(per_image[1], options.min_pairs_per_image);
  EXPECT_LT(per_image[1], per_image[0]);
  EXPECT_GT(median_baseline[1], 0.3);
  EXPECT_GT(cross_ring[1], 0.15);

  // A configured maximum caps the partners (e.g. 6 in a batch config).
  MatchingOptions capped = options;
  capped.max_pairs_per_image = 3;
  EXPECT_EQ(PartnersPerImage(capped, 80), 3);
  EXPECT_EQ(PartnersPerImage(capped, 800), 3);

  // Without the parallax target and the spread, the dense orbit's partners are its next frames.
  options.target_parallax_deg = 0;
  options.partner_spread = 0;
  const Reconstruction dense = OrbitPoses(400);
  const auto nearest = SelectPairs(options, dense);
  std::vector<double> baselines;
  for (const auto& [a, b] : nearest) baselines.push_back((dense.Centre(a) - dense.Centre(b)).norm());
  std::sort(baselines.begin(), baselines.end());
  std::printf("nearest only: median baseline %.3f m\n", baselines[baselines.size() / 2]);
  EXPECT_LT(baselines[baselines.size() / 2], 0.15);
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
