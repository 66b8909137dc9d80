#include "recon/matching.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <mutex>
#include <numeric>
#include <unordered_map>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>

#include "core/error.h"
#include "core/parallel.h"
#include "core/stats.h"

namespace mavis {

void MatchingOptions::Check() const {
  MAVIS_CHECK_INPUT(min_baseline >= 0 && max_baseline > min_baseline,
                    "matching.min_baseline/max_baseline: {} / {} must satisfy 0 <= min < max", min_baseline,
                    max_baseline);
  MAVIS_CHECK_INPUT(max_view_angle_deg > 0 && max_view_angle_deg <= 180,
                    "matching.max_view_angle_deg: {} is not in (0, 180]", max_view_angle_deg);
  MAVIS_CHECK_INPUT(scene_depth >= 0, "matching.scene_depth: {} must be positive (0: from the data)", scene_depth);
  MAVIS_CHECK_INPUT(min_overlap >= 0 && min_overlap <= 1, "matching.min_overlap: {} is not in [0, 1]", min_overlap);
  MAVIS_CHECK_INPUT(max_pairs_per_image > 0, "matching.max_pairs_per_image: {} must be positive",
                    max_pairs_per_image);
  MAVIS_CHECK_INPUT(min_pairs_per_image > 0, "matching.min_pairs_per_image: {} must be positive",
                    min_pairs_per_image);
  MAVIS_CHECK_INPUT(pair_budget >= 0, "matching.pair_budget: {} must not be negative", pair_budget);
  MAVIS_CHECK_INPUT(target_parallax_deg >= 0 && target_parallax_deg < 90,
                    "matching.target_parallax_deg: {} is not in [0, 90)", target_parallax_deg);
  MAVIS_CHECK_INPUT(partner_spread >= 0 && partner_spread <= 2, "matching.partner_spread: {} is not in [0, 2]",
                    partner_spread);
  MAVIS_CHECK_INPUT(ratio > 0 && ratio <= 1, "matching.ratio: {} is not in (0, 1]", ratio);
  MAVIS_CHECK_INPUT(epipolar_sigmas > 0, "matching.epipolar_sigmas: {} must be positive", epipolar_sigmas);
  MAVIS_CHECK_INPUT(ransac_threshold_px > 0, "matching.ransac_threshold_px: {} must be positive",
                    ransac_threshold_px);
  MAVIS_CHECK_INPUT(min_matches >= 5, "matching.min_matches: {} must be at least 5", min_matches);
}

namespace {

// World points spread over the frustum around the expected scene depth.
std::vector<Eigen::Vector3d> FrustumSamples(const MatchingOptions& o, const Camera& camera, const Rigid3d& cam_from_world) {
  const Rigid3d world_from_cam = cam_from_world.Inverse();
  std::vector<Eigen::Vector3d> samples;
  for (int gy = 0; gy < 4; ++gy) {
    for (int gx = 0; gx < 4; ++gx) {
      const Eigen::Vector2d px((gx + 0.5) / 4.0 * camera.width, (gy + 0.5) / 4.0 * camera.height);
      const Eigen::Vector3d ray = camera.CamFromImg(px);
      for (double f : {0.6, 1.0, 1.6}) samples.push_back(world_from_cam * (ray * (o.scene_depth * f)));
    }
  }
  return samples;
}

double Overlap(const Camera& camera, const std::vector<Eigen::Vector3d>& samples, const Rigid3d& cam_from_world) {
  int seen = 0;
  for (const Eigen::Vector3d& x : samples) {
    const Eigen::Vector3d p = cam_from_world * x;
    if (p.z() <= 0.05) continue;
    const Eigen::Vector2d px = camera.ImgFromCam(p);
    if (px.x() >= 0 && px.y() >= 0 && px.x() < camera.width && px.y() < camera.height) ++seen;
  }
  return static_cast<double>(seen) / static_cast<double>(samples.size());
}

// Hand-written exact 2-NN in L2 (none of the installed libraries computes it by GEMM; OpenCV's
// brute force matcher takes the distances one by one): |a-b|² = |a|² + |b|² - 2a·b with a·b
// from one float GEMM per block of queries (Eigen), then a branch-free top-2 per query.
// On 4000 SIFT descriptors per image it takes less than half the time of OpenCV's FLANN k-d trees
// (4 trees, 64 checks), which also missed the true nearest neighbour for a quarter of them.
std::vector<std::vector<cv::DMatch>> NearestTwoL2(const cv::Mat& query, const cv::Mat& train) {
  using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const cv::Mat q = query.isContinuous() ? query : query.clone();
  const cv::Mat t = train.isContinuous() ? train : train.clone();
  const int nq = q.rows, nt = t.rows, dim = q.cols;
  const Eigen::Map<const RowMatrix> a(q.ptr<float>(), nq, dim), b(t.ptr<float>(), nt, dim);
  const Eigen::VectorXf b_norm = b.rowwise().squaredNorm();
  const float* bn = b_norm.data();
  constexpr int kBlock = 128, kLanes = 8;
  RowMatrix dots(std::min(kBlock, nq), nt);
  std::vector<std::vector<cv::DMatch>> out(nq);
  for (int r0 = 0; r0 < nq; r0 += kBlock) {
    const int n = std::min(kBlock, nq - r0);
    dots.topRows(n).noalias() = a.middleRows(r0, n) * b.transpose();
    for (int i = 0; i < n; ++i) {
      const float* row = dots.row(i).data();
      // Per lane: best and second-best of |b|² - 2a·b and the best's block start.
      float best[kLanes], second[kLanes];
      int index[kLanes];
      for (int l = 0; l < kLanes; ++l) best[l] = second[l] = std::numeric_limits<float>::max(), index[l] = -1;
      int j = 0;
      for (; j + kLanes <= nt; j += kLanes) {
        for (int l = 0; l < kLanes; ++l) {
          const float d = bn[j + l] - 2.0f * row[j + l];
          second[l] = std::min(second[l], std::max(best[l], d));
          index[l] = d < best[l] ? j : index[l];
          best[l] = std::min(best[l], d);
        }
      }
      float d1 = std::numeric_limits<float>::max(), d2 = d1;
      int j1 = -1;
      const auto push = [&](float d, int k) {
        if (d >= d2) return;
        if (d < d1) {
          d2 = d1, d1 = d, j1 = k;
        } else {
          d2 = d;
        }
      };
      for (int l = 0; l < kLanes; ++l) {
        if (index[l] >= 0) push(best[l], index[l] + l);
        push(second[l], -1);  // never the best: its lane's best came first
      }
      for (; j < nt; ++j) push(bn[j] - 2.0f * row[j], j);
      if (j1 < 0 || d2 == std::numeric_limits<float>::max()) continue;
      const float a_norm = a.row(r0 + i).squaredNorm();
      const int qi = r0 + i;
      out[qi] = {cv::DMatch(qi, j1, std::sqrt(std::max(0.0f, a_norm + d1))),
                 cv::DMatch(qi, -1, std::sqrt(std::max(0.0f, a_norm + d2)))};
    }
  }
  return out;
}

}  // namespace

SceneDepth EstimateSceneDepth(const Reconstruction& rec, const std::vector<Eigen::Vector3d>& points,
                              double max_view_angle_deg) {
  const int n = static_cast<int>(rec.images.size());
  std::vector<double> per_frame;
  SceneDepth out;
  if (!points.empty()) {
    // A few thousand points tell the depth as well as all of them.
    const std::size_t step = std::max<std::size_t>(1, points.size() / 4000);
    for (int i = 0; i < n; ++i) {
      std::vector<double> depths;
      for (std::size_t p = 0; p < points.size(); p += step) {
        const Eigen::Vector3d x = rec.images[i].cam_from_world * points[p];
        if (x.z() <= 0) continue;
        const Eigen::Vector2d px = rec.camera.ImgFromCam(x);
        if (px.x() >= 0 && px.y() >= 0 && px.x() < rec.camera.width && px.y() < rec.camera.height) depths.push_back(x.z());
      }
      if (depths.size() >= 10) per_frame.push_back(Quantile(depths, 0.5));
    }
    out.source = "sparse points";
  }
  if (per_frame.size() < 3) {
    per_frame.clear();
    const double min_cos = std::cos(max_view_angle_deg * M_PI / 180.0), max_cos = std::cos(5.0 * M_PI / 180.0);
    std::vector<Eigen::Vector3d> centre(n), axis(n);
    for (int i = 0; i < n; ++i) {
      centre[i] = rec.Centre(i);
      axis[i] = rec.images[i].cam_from_world.rotation.conjugate() * Eigen::Vector3d::UnitZ();
    }
    std::vector<std::vector<double>> depths(n);
    for (int i = 0; i < n; ++i) {
      for (int j = i + 1; j < n; ++j) {
        const double c = axis[i].dot(axis[j]);
        if (c < min_cos || c > max_cos) continue;
        // Closest points centre_i + s axis_i and centre_j + t axis_j of the two lines.
        const Eigen::Vector3d w = centre[i] - centre[j];
        const double d = axis[i].dot(w), e = axis[j].dot(w), den = 1 - c * c;
        const double s = (c * e - d) / den, t = (e - c * d) / den;
        if (s <= 0 || t <= 0) continue;
        const double gap = (centre[i] + s * axis[i] - centre[j] - t * axis[j]).norm();
        if (gap > 0.25 * std::min(s, t)) continue;
        depths[i].push_back(s);
        depths[j].push_back(t);
      }
    }
    for (int i = 0; i < n; ++i)
      if (depths[i].size() >= 2) per_frame.push_back(Quantile(depths[i], 0.5));
    out.source = "optical axes";
  }
  if (per_frame.size() < 3) return {};
  out.depth = Quantile(per_frame, 0.5);
  out.frames = static_cast<int>(per_frame.size());
  return out;
}

int PartnersPerImage(const MatchingOptions& o, int images) {
  const int share = images > 0 ? (o.pair_budget + images - 1) / images : o.max_pairs_per_image;
  // A configured maximum below the minimum wins (configs that cap the partners).
  return std::min(o.max_pairs_per_image, std::max(o.min_pairs_per_image, share));
}

std::vector<std::pair<int, int>> SelectPairs(const MatchingOptions& o, const Reconstruction& rec) {
  o.Check();
  MAVIS_CHECK_INPUT(o.scene_depth > 0, "SelectPairs: matching.scene_depth must be resolved (> 0), got {}", o.scene_depth);
  const int n = static_cast<int>(rec.images.size());
  std::vector<std::vector<Eigen::Vector3d>> samples(n);
  std::vector<Eigen::Vector3d> centre(n), axis(n);
  ParallelFor(n, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      samples[i] = FrustumSamples(o, rec.camera, rec.images[i].cam_from_world);
      centre[i] = rec.Centre(static_cast<int>(i));
      axis[i] = rec.images[i].cam_from_world.rotation.conjugate() * Eigen::Vector3d::UnitZ();
    }
  });
  const double min_cos = std::cos(o.max_view_angle_deg * M_PI / 180.0);
  const double target = o.target_parallax_deg * M_PI / 180.0;
  const double max_turn = o.max_view_angle_deg * M_PI / 180.0 * (1.0 + 1e-9);
  struct Candidate {
    double score;
    int partner;
  };
  // Every pair is scored once (the overlap test is the cost: n² / 2 pairs of 48 projections).
  std::vector<std::vector<Candidate>> partners(n);
  std::vector<std::mutex> locks(n);
  ParallelFor(n, [&](std::size_t begin, std::size_t end) {
    for (int i = static_cast<int>(begin); i < static_cast<int>(end); ++i) {
      for (int j = i + 1; j < n; ++j) {
        const double baseline = (centre[i] - centre[j]).norm();
        if (baseline < o.min_baseline || baseline > o.max_baseline || axis[i].dot(axis[j]) < min_cos) continue;
        const double overlap = std::min(Overlap(rec.camera, samples[i], rec.images[j].cam_from_world),
                                        Overlap(rec.camera, samples[j], rec.images[i].cam_from_world));
        if (overlap < o.min_overlap) continue;
        // Parallax the baseline gives at the scene depth, and the turn between the optical axes:
        // descriptors match worse, and repeated structure fools RANSAC more, the more it turns.
        const double parallax = 2.0 * std::atan(baseline / (2.0 * o.scene_depth));
        const double turn = std::acos(std::clamp(axis[i].dot(axis[j]), -1.0, 1.0));
        const double score = overlap * (target > 0 ? std::min(1.0, parallax / target) : 1.0) *
                             (1.0 - turn / max_turn);
        {
          std::lock_guard lock(locks[i]);
          partners[i].push_back({score, j});
        }
        std::lock_guard lock(locks[j]);
        partners[j].push_back({score, i});
      }
    }
  }, 4);
  std::vector<std::pair<int, int>> pairs;
  const auto cap = static_cast<std::size_t>(PartnersPerImage(o, n));
  for (int i = 0; i < n; ++i) {
    std::vector<Candidate>& p = partners[i];
    std::sort(p.begin(), p.end(), [](const Candidate& a, const Candidate& b) {
      return a.score > b.score || (a.score == b.score && a.partner < b.partner);
    });
    // Best score first among candidates spread apart: one that lies closer to a chosen partner
    // than `spread` x its own baseline sees nearly what that partner sees, from nearly there.
    // At partner_spread 1 the first pass keeps partners in directions ~60° or more apart (along
    // the path, to the neighbouring pass or turn); the second, at half of it, spreads baselines
    // along a direction; the last takes the rest by score alone.
    std::vector<int> chosen;
    std::vector<bool> taken(p.size(), false);
    for (const double spread : {o.partner_spread, 0.5 * o.partner_spread, 0.0}) {
      for (std::size_t k = 0; k < p.size() && chosen.size() < cap; ++k) {
        if (taken[k]) continue;
        const Eigen::Vector3d& c = centre[p[k].partner];
        const double reach = spread * (c - centre[i]).norm();
        bool covered = false;
        for (int q : chosen) covered = covered || (c - centre[q]).norm() < reach;
        if (covered) continue;
        chosen.push_back(p[k].partner);
        taken[k] = true;
      }
    }
    for (int j : chosen) pairs.emplace_back(std::min(i, j), std::max(i, j));
  }
  std::sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
  return pairs;
}

Eigen::Matrix3d EssentialFromPoses(const Rigid3d& cam1_from_world, const Rigid3d& cam2_from_world) {
  const Rigid3d cam2_from_cam1 = cam2_from_world * cam1_from_world.Inverse();
  const Eigen::Vector3d& t = cam2_from_cam1.translation;
  Eigen::Matrix3d tx;
  tx << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
  return tx * cam2_from_cam1.rotation.toRotationMatrix();
}

double SampsonDistance(const Eigen::Matrix3d& e, const Eigen::Vector2d& x1, const Eigen::Vector2d& x2) {
  const Eigen::Vector3d h1 = x1.homogeneous(), h2 = x2.homogeneous();
  const Eigen::Vector3d ex1 = e * h1, etx2 = e.transpose() * h2;
  const double num = h2.dot(ex1);
  const double den = ex1.x() * ex1.x() + ex1.y() * ex1.y() + etx2.x() * etx2.x() + etx2.y() * etx2.y();
  return den > 0 ? std::abs(num) / std::sqrt(den) : std::abs(num);
}

PairTolerance PairToleranceFromPriors(const MatchingOptions& o, const Camera& camera, double prior_position_sigma,
                                      double prior_rotation_sigma_deg) {
  MAVIS_CHECK_INPUT(o.scene_depth > 0, "PairToleranceFromPriors: matching.scene_depth must be resolved (> 0)");
  const double f = std::max(camera.fx(), camera.fy());
  // Two independent frame errors add up (√2); a rotation error moves rays by its angle, a
  // position error by itself over the depth.
  const double pose = std::sqrt(2.0) * (prior_rotation_sigma_deg * M_PI / 180.0 + prior_position_sigma / o.scene_depth);
  PairTolerance t;
  t.sampson = o.epipolar_sigmas * pose + 2.0 * o.ransac_threshold_px / f;
  // 1 degree on top: the essential matrix of a short baseline has its own rotation error.
  t.rotation_deg = o.epipolar_sigmas * std::sqrt(2.0) * prior_rotation_sigma_deg + 1.0;
  t.position_m = o.epipolar_sigmas * std::sqrt(2.0) * prior_position_sigma;
  return t;
}

PairMatches MatchPair(const MatchingOptions& o, const Reconstruction& rec, int i1, int i2, const cv::Mat& d1,
                      const cv::Mat& d2, const PairTolerance& tolerance) {
  PairMatches out{i1, i2, {}};
  if (d1.rows < 2 || d2.rows < 2) return out;
  std::vector<std::vector<cv::DMatch>> knn;
  if (d1.type() == CV_32F) knn = NearestTwoL2(d1, d2);
  else cv::BFMatcher(cv::NORM_HAMMING).knnMatch(d1, d2, knn, 2);
  const RefineImage& im1 = rec.images[i1];
  const RefineImage& im2 = rec.images[i2];
  const Eigen::Matrix3d e = EssentialFromPoses(im1.cam_from_world, im2.cam_from_world);
  std::vector<std::pair<int, int>> candidates;
  std::vector<int> used(d2.rows, -1);
  for (const auto& m : knn) {
    if (m.size() < 2 || m[0].distance > o.ratio * m[1].distance) continue;
    const int a = m[0].queryIdx, b = m[0].trainIdx;
    if (SampsonDistance(e, im1.rays[a], im2.rays[b]) > tolerance.sampson) continue;
    if (used[b] >= 0) {  // two keypoints claim the same partner: neither is trusted
      candidates[used[b]].second = -1;
      continue;
    }
    used[b] = static_cast<int>(candidates.size());
    candidates.emplace_back(a, b);
  }
  std::erase_if(candidates, [](const auto& c) { return c.second < 0; });
  if (static_cast<int>(candidates.size()) < o.min_matches) return out;
  std::vector<cv::Point2d> p1, p2;
  for (const auto& [a, b] : candidates) {
    p1.emplace_back(im1.rays[a].x(), im1.rays[a].y());
    p2.emplace_back(im2.rays[b].x(), im2.rays[b].y());
  }
  const double f = std::max(rec.camera.fx(), rec.camera.fy());
  const cv::Mat eye = cv::Mat::eye(3, 3, CV_64F);
  // RANSAC draws from OpenCV's thread-local generator: seed it per pair so runs repeat.
  cv::theRNG().state = 0x9E3779B97F4A7C15ULL ^ (static_cast<std::uint64_t>(i1) << 32 | static_cast<std::uint32_t>(i2));
  cv::Mat mask;
  const cv::Mat essential = cv::findEssentialMat(p1, p2, eye, cv::RANSAC, 0.999, o.ransac_threshold_px / f, mask);
  if (essential.rows < 3 || mask.empty()) return out;
  // A repeated texture (the same face on every side of a column) gives a consensus for a
  // wrong relative pose that the Sampson band alone lets through: RANSAC's pose must agree
  // with the priors' (cheirality-checked decomposition; it also drops points behind a camera).
  cv::Mat r_cv, t_cv;
  if (cv::recoverPose(essential.rowRange(0, 3), p1, p2, eye, r_cv, t_cv, mask) < o.min_matches) return out;
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  for (int i = 0; i < 3; ++i) {
    t[i] = t_cv.at<double>(i);
    for (int j = 0; j < 3; ++j) r(i, j) = r_cv.at<double>(i, j);
  }
  const Rigid3d prior = im2.cam_from_world * im1.cam_from_world.Inverse();
  out.rotation_deviation_deg = RotationAngleDeg(Eigen::Quaterniond(r), prior.rotation);
  const double baseline = prior.translation.norm();
  out.direction_deviation_deg =
      baseline > 0 ? std::acos(std::clamp(t.normalized().dot(prior.translation / baseline), -1.0, 1.0)) * 180.0 / M_PI
                   : 0.0;
  const double max_direction_deg =
      baseline > tolerance.position_m ? std::asin(tolerance.position_m / baseline) * 180.0 / M_PI + tolerance.rotation_deg
                                      : 180.0;
  if (out.rotation_deviation_deg > tolerance.rotation_deg || out.direction_deviation_deg > max_direction_deg) {
    out.prior_conflict = true;
    return out;
  }
  for (std::size_t k = 0; k < candidates.size(); ++k) {
    if (mask.at<std::uint8_t>(static_cast<int>(k))) out.matches.push_back(candidates[k]);
  }
  if (static_cast<int>(out.matches.size()) < o.min_matches) out.matches.clear();
  return out;
}

int BuildTracks(const std::vector<PairMatches>& pairs, Reconstruction& rec) {
  const std::size_t n = rec.images.size();
  std::vector<std::size_t> offset(n + 1, 0);
  for (std::size_t i = 0; i < n; ++i) offset[i + 1] = offset[i] + rec.images[i].keypoints.size();
  std::vector<std::size_t> parent(offset[n]);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](std::size_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  std::vector<bool> matched(offset[n], false);
  for (const PairMatches& pm : pairs) {
    for (const auto& [a, b] : pm.matches) {
      const std::size_t u = offset[pm.image1] + a, v = offset[pm.image2] + b;
      matched[u] = matched[v] = true;
      const std::size_t ru = find(u), rv = find(v);
      if (ru != rv) parent[std::max(ru, rv)] = std::min(ru, rv);
    }
  }
  std::unordered_map<std::size_t, std::size_t> track_of_root;
  std::vector<std::vector<TrackElement>> tracks;
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t k = 0; k < rec.images[i].keypoints.size(); ++k) {
      const std::size_t node = offset[i] + k;
      if (!matched[node]) continue;
      auto [it, inserted] = track_of_root.try_emplace(find(node), tracks.size());
      if (inserted) tracks.emplace_back();
      tracks[it->second].push_back({static_cast<int>(i), static_cast<int>(k)});
    }
  }
  rec.points.clear();
  int dropped = 0;
  for (std::vector<TrackElement>& track : tracks) {
    bool conflict = false;
    for (std::size_t a = 1; a < track.size(); ++a) conflict |= track[a].image == track[a - 1].image;
    if (conflict || track.size() < 2) {
      ++dropped;
      continue;
    }
    Point3D p;
    p.track = std::move(track);
    rec.points.push_back(std::move(p));
  }
  return dropped;
}

}  // namespace mavis
