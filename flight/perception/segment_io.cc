// The segment stage's files and its scores against a labelled map.
#include <algorithm>
#include <chrono>
#include <map>
#include <unordered_map>

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include "core/error.h"
#include "core/fs.h"
#include "datasets/point_cloud.h"
#include "flight/perception/segment.h"

namespace mavis {
namespace {

nlohmann::json Vec3(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

nlohmann::json Scores(double tp, double predicted, double truth) {
  const double precision = predicted > 0 ? tp / predicted : 1.0;
  const double recall = truth > 0 ? tp / truth : 1.0;
  const double f1 = precision + recall > 0 ? 2 * precision * recall / (precision + recall) : 0.0;
  return {{"precision", precision}, {"recall", recall}, {"f1", f1}};
}

// Truth labels for our points: the same cloud when the points coincide, else each point takes
// the label of the nearest truth point within `reach` (0 / -1 beyond it).
void TruthForPoints(const std::vector<Eigen::Vector3f>& points, const LabelledCloud& truth, double reach,
                    std::vector<std::uint8_t>* label, std::vector<std::int32_t>* instance) {
  const bool has_instance = truth.has_instances();
  bool same = truth.size() == points.size();
  for (std::size_t i = 0; same && i < points.size(); ++i) {
    const bool both_nan = !points[i].allFinite() && !truth.points[i].allFinite();
    same = both_nan || (points[i] - truth.points[i]).squaredNorm() < 1e-8f;
  }
  label->assign(points.size(), 0);
  instance->assign(points.size(), -1);
  if (same) {
    *label = truth.label;
    if (has_instance) *instance = truth.instance;
    return;
  }
  auto cloud = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  std::vector<std::size_t> index;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    if (!truth.points[i].allFinite()) continue;
    cloud->push_back(pcl::PointXYZ(truth.points[i].x(), truth.points[i].y(), truth.points[i].z()));
    index.push_back(i);
  }
  if (cloud->empty()) return;
  pcl::search::KdTree<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  pcl::Indices k(1);
  std::vector<float> d2(1);
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite()) continue;
    if (tree.nearestKSearch(pcl::PointXYZ(points[i].x(), points[i].y(), points[i].z()), 1, k, d2) < 1) continue;
    if (d2[0] > reach * reach) continue;
    (*label)[i] = truth.label[index[k[0]]];
    if (has_instance) (*instance)[i] = truth.instance[index[k[0]]];
  }
}

}  // namespace

nlohmann::json SegmentMetrics(const std::vector<std::uint8_t>& label, const std::vector<std::int32_t>& instance,
                              const std::vector<std::uint8_t>& true_label,
                              const std::vector<std::int32_t>& true_instance, double min_iou,
                              std::int64_t min_truth_points) {
  const std::size_t n = label.size();
  MAVIS_CHECK_INPUT(instance.size() == n && true_label.size() == n && true_instance.size() == n,
                    "segment metrics: {} labels, {} instances, {} true labels, {} true instances differ", n,
                    instance.size(), true_label.size(), true_instance.size());
  nlohmann::json out;
  std::vector<std::vector<std::int64_t>> confusion(5, std::vector<std::int64_t>(5, 0));
  for (std::size_t i = 0; i < n; ++i) {
    if (label[i] < 5 && true_label[i] < 5) ++confusion[true_label[i]][label[i]];
  }
  out["confusion"] = confusion;  // rows: true label, columns: predicted label
  for (Label surface : {Label::kGround, Label::kRoof}) {
    const auto l = static_cast<std::uint8_t>(surface);
    double tp = 0, predicted = 0, truth = 0;
    for (std::size_t i = 0; i < n; ++i) {
      predicted += label[i] == l, truth += true_label[i] == l, tp += label[i] == l && true_label[i] == l;
    }
    out[LabelName(surface)] = Scores(tp, predicted, truth);
    out[LabelName(surface)]["points"] = truth;
  }
  for (Label cls : {Label::kColumn, Label::kWall}) {
    const auto l = static_cast<std::uint8_t>(cls);
    std::map<std::int32_t, double> pred_size, true_size;
    std::map<std::pair<std::int32_t, std::int32_t>, double> both;
    double true_points = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const bool p = label[i] == l && instance[i] >= 0, t = true_label[i] == l && true_instance[i] >= 0;
      true_points += true_label[i] == l;
      if (p) pred_size[instance[i]] += 1;
      if (t) true_size[true_instance[i]] += 1;
      if (p && t) both[{instance[i], true_instance[i]}] += 1;
    }
    struct Pair {
      double iou, inter;
      std::int32_t p, t;
    };
    // Truth instances the map hardly shows (the survey never saw them) cannot be found.
    std::vector<std::int32_t> unobserved;
    for (auto it = true_size.begin(); it != true_size.end();) {
      if (it->second < static_cast<double>(min_truth_points)) {
        unobserved.push_back(it->first);
        it = true_size.erase(it);
      } else {
        ++it;
      }
    }
    std::vector<Pair> pairs;
    for (const auto& [key, inter] : both) {
      if (!true_size.count(key.second)) continue;
      const double iou = inter / (pred_size[key.first] + true_size[key.second] - inter);
      if (iou >= min_iou) pairs.push_back({iou, inter, key.first, key.second});
    }
    std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) { return a.iou > b.iou; });
    std::map<std::int32_t, std::int32_t> matched_pred, matched_true;
    double matched_points = 0, iou_sum = 0;
    for (const Pair& q : pairs) {
      if (matched_pred.count(q.p) || matched_true.count(q.t)) continue;
      matched_pred[q.p] = q.t, matched_true[q.t] = q.p;
      matched_points += q.inter, iou_sum += q.iou;
    }
    const double m = static_cast<double>(matched_true.size());
    nlohmann::json j = Scores(m, static_cast<double>(pred_size.size()), static_cast<double>(true_size.size()));
    j["predicted"] = pred_size.size();
    j["truth"] = true_size.size();
    j["matched"] = matched_true.size();
    j["mean_iou"] = m > 0 ? iou_sum / m : 0.0;
    std::vector<std::int32_t> missed;
    for (const auto& [id, size] : true_size) {
      if (!matched_true.count(id)) missed.push_back(id);
    }
    j["missed_truth_ids"] = missed;
    j["unobserved_truth_ids"] = unobserved;
    if (cls == Label::kWall) out["wall_extraction_ratio"] = true_points > 0 ? matched_points / true_points : 1.0;
    out[LabelName(cls)] = j;
  }
  return out;
}

nlohmann::json InstancesJson(const Segmentation& s) {
  nlohmann::json list = nlohmann::json::array();
  for (std::size_t k = 0; k < s.instances.size(); ++k) {
    nlohmann::json j = InstanceToJson(s.instances[k]);
    j["points"] = s.instance_points[k];
    if (s.instances[k].label == Label::kColumn) j["axis"] = Vec3(s.column_axis[k]);
    list.push_back(std::move(j));
  }
  return {{"instances", list},
          {"ground_found", s.ground_found},
          {"roof_found", s.roof_found},
          {"ground_normal", Vec3(s.ground_normal)},
          {"roof_normal", Vec3(s.roof_normal)}};
}

nlohmann::json RunSegment(const SegmentOptions& options, const std::filesystem::path& map_ply,
                          const std::filesystem::path* truth_ply, const std::filesystem::path& out_dir) {
  options.Check();
  const auto start = std::chrono::steady_clock::now();
  LabelledCloud map = ReadCloud(map_ply);
  LabelledCloud truth;
  if (truth_ply) {
    truth = *truth_ply == map_ply ? map : ReadCloud(*truth_ply);
    MAVIS_CHECK_INPUT(truth.has_labels(), "{}: the truth cloud has no 'label' property", truth_ply->string());
  }
  Segmentation s = Segment(options, map.points);

  std::filesystem::create_directories(out_dir);
  LabelledCloud segments{std::move(map.points), s.label, s.instance};
  WriteCloud(out_dir / "segments.ply", segments);
  WriteFileAtomic(out_dir / "instances.json", InstancesJson(s).dump(1) + "\n");

  nlohmann::json result;
  result["points"] = segments.size();
  result["far_points"] = s.far_points;
  std::map<std::string, int> classes;
  for (const SiteInstance& in : s.instances) ++classes[LabelName(in.label)];
  result["instances"] = classes;
  result["timings"] = s.timings;
  if (truth_ply) {
    std::vector<std::uint8_t> true_label;
    std::vector<std::int32_t> true_instance;
    TruthForPoints(segments.points, truth, 2 * options.voxel_size, &true_label, &true_instance);
    result["metrics"] = SegmentMetrics(s.label, s.instance, true_label, true_instance);
    WriteFileAtomic(out_dir / "metrics.json", result.dump(1) + "\n");
  }
  result["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace mavis
