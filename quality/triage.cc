#include "quality/triage.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "core/log.h"
#include "core/markup.h"
#include "core/parallel.h"
#include "datasets/capture_log.h"

namespace mavis {

void TriageOptions::Check() const {
  MAVIS_CHECK_INPUT(thumbnails >= 0, "TriageOptions.thumbnails: {} must not be negative", thumbnails);
  MAVIS_CHECK_INPUT(thumbnail_width >= 16, "TriageOptions.thumbnail_width: {} must be at least 16", thumbnail_width);
  MAVIS_CHECK_INPUT(policy == "niqe" || policy == "relative" || policy == "combined",
                    "TriageOptions.policy: '{}' is not one of niqe, relative, combined", policy);
  MAVIS_CHECK_INPUT(analysis_width == 0 || analysis_width >= kNiqeBlock,
                    "TriageOptions.analysis_width: {} must be 0 or at least {}", analysis_width, kNiqeBlock);
  MAVIS_CHECK_INPUT(s_dis >= 0 && s_dis <= 1, "TriageOptions.s_dis: {} is not in [0, 1]", s_dis);
  MAVIS_CHECK_INPUT(relative_threshold > 0 && relative_threshold <= 1,
                    "TriageOptions.relative_threshold: {} is not in (0, 1]", relative_threshold);
  MAVIS_CHECK_INPUT(isotropy_veto > 0 && isotropy_veto <= 1.0001, "TriageOptions.isotropy_veto: {} is not in (0, 1]",
                    isotropy_veto);
  MAVIS_CHECK_INPUT(window >= 1, "TriageOptions.window: {} must be at least 1", window);
  MAVIS_CHECK_INPUT(reference_quantile >= 0 && reference_quantile <= 1,
                    "TriageOptions.reference_quantile: {} is not in [0, 1]", reference_quantile);
  MAVIS_CHECK_INPUT(niqe_outlier_ratio >= 1, "TriageOptions.niqe_outlier_ratio: {} must be at least 1",
                    niqe_outlier_ratio);
  MAVIS_CHECK_INPUT(fine_sigma >= 0 && fine_sigma <= 2, "TriageOptions.fine_sigma: {} is not in [0, 2]", fine_sigma);
  MAVIS_CHECK_INPUT(tiles_x >= 1 && tiles_x <= 16, "TriageOptions.tiles_x: {} is not in [1, 16]", tiles_x);
  MAVIS_CHECK_INPUT(tiles_y >= 1 && tiles_y <= 16, "TriageOptions.tiles_y: {} is not in [1, 16]", tiles_y);
  MAVIS_CHECK_INPUT(blur_threshold_px >= 0, "TriageOptions.blur_threshold_px: {} is negative", blur_threshold_px);
  MAVIS_CHECK_INPUT(blur_band_px >= 0, "TriageOptions.blur_band_px: {} is negative", blur_band_px);
}

FrameMeasures MeasureFrame(const cv::Mat& image, const TriageOptions& options, const NiqeModel& model,
                           const std::string& where) {
  FrameMeasures m;
  m.sharpness = MeasureSharpness(image, options.fine_sigma, options.tiles_x, options.tiles_y);
  cv::Mat analysed = image;
  if (options.analysis_width > 0 && image.cols != options.analysis_width) {
    const double scale = static_cast<double>(options.analysis_width) / image.cols;
    cv::resize(image, analysed, cv::Size(options.analysis_width, std::max(1, static_cast<int>(std::lround(image.rows * scale)))),
               0, 0, scale < 1 ? cv::INTER_AREA : cv::INTER_CUBIC);
  }
  m.niqe = NiqeScore(analysed, model, where);
  return m;
}

namespace {

double Quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(v.size() - 1, lo + 1);
  return v[lo] + (pos - lo) * (v[hi] - v[lo]);
}

std::string ReasonKey(const std::string& reason) { return reason.substr(0, reason.find(':')); }

}  // namespace

std::vector<FrameQuality> DecideTriage(const std::vector<int>& ids, const std::vector<FrameMeasures>& measures,
                                       const TriageOptions& options) {
  options.Check();
  MAVIS_CHECK_INPUT(ids.size() == measures.size(), "DecideTriage: {} ids for {} measures", ids.size(), measures.size());
  const std::size_t n = ids.size();
  std::vector<FrameQuality> out(n);
  if (n == 0) return out;
  for (const FrameMeasures& m : measures) {
    MAVIS_CHECK_INPUT(m.sharpness.NumTiles() == measures[0].sharpness.NumTiles() &&
                          m.sharpness.fine.size() == static_cast<std::size_t>(m.sharpness.NumTiles()),
                      "DecideTriage: frames measured on different sharpness grids");
  }
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  std::vector<double> niqes;
  for (const FrameMeasures& m : measures) {
    lo = std::min(lo, m.niqe);
    hi = std::max(hi, m.niqe);
    niqes.push_back(m.niqe);
  }
  const double median_niqe = Quantile(niqes, 0.5);
  // Relative sharpness, in three normalisations (docs/quality.md, "Relative sharpness"):
  // 1. per tile and direction, by the neighbours' reference_quantile (median) of the same;
  // 2. by the same for the perpendicular direction, when that is below 1: a content change
  //    between neighbours (a spiral scan turns 20 degrees a frame) lowers the detail in every
  //    direction, motion blur only along the motion;
  // 3. by the flight's median, so a flight whose content varies a lot from frame to frame
  //    (all values spread low) is judged against its own typical frame.
  // Per direction the worse half of the textured tiles is averaged (blur of half the frame counts nearly
  // in full); the frame's value is the minimum over the directions.
  std::vector<double> raw(n, 1.0), isotropy(n, 1.0);
  std::vector<int> weakest(n, 0);
  const int tiles = measures[0].sharpness.NumTiles();
  // Worse-half mean of value(t) over the textured tiles `used`.
  std::vector<int> used;
  std::vector<double> v;
  auto worse_half = [&](auto value) {
    v.clear();
    for (int t : used) v.push_back(value(t));
    const std::size_t worse = (v.size() + 1) / 2;
    std::partial_sort(v.begin(), v.begin() + worse, v.end());
    return std::accumulate(v.begin(), v.begin() + worse, 0.0) / worse;
  };
  for (std::size_t i = 0; i < n; ++i) {
    const DirectionalSharpness& s = measures[i].sharpness;
    // Textureless tiles (a plain wall: fine energy at the noise level, coarse energy from a
    // single edge) give ratios that say nothing about blur; leave out the tiles with less than
    // kTexturedFraction of the frame's median tile fine energy.
    constexpr double kTexturedFraction = 0.25;
    std::vector<double> energy(tiles);
    for (int t = 0; t < tiles; ++t) energy[t] = s.fine[t][0] + s.fine[t][1] + s.fine[t][2] + s.fine[t][3];
    const double median_energy = Quantile(energy, 0.5);
    used.clear();
    for (int t = 0; t < tiles; ++t) {
      if (energy[t] >= kTexturedFraction * median_energy) used.push_back(t);
    }
    // The frame's own anisotropy, needing no neighbour: per direction, the worse-half tile mean
    // of its detail ratio over the perpendicular direction's; the minimum over the directions.
    for (int d = 0; d < 4; ++d) {
      isotropy[i] = std::min(isotropy[i], worse_half([&](int t) {
        const double perp = s.Ratio(t, (d + 2) % 4);
        return perp > 0 ? s.Ratio(t, d) / perp : 1.0;
      }));
    }
    const std::size_t begin = i >= static_cast<std::size_t>(options.window) ? i - options.window : 0;
    const std::size_t end = std::min(n, i + options.window + 1);
    if (end - begin <= 1) continue;
    std::vector<std::array<double, 4>> rel(tiles);
    std::vector<double> nb;
    for (int t : used) {
      for (int d = 0; d < 4; ++d) {
        nb.clear();
        for (std::size_t j = begin; j < end; ++j) {
          if (j != i) nb.push_back(measures[j].sharpness.Ratio(t, d));
        }
        const double ref = Quantile(nb, options.reference_quantile);
        rel[t][d] = ref > 0 ? s.Ratio(t, d) / ref : 1.0;
      }
    }
    double best = std::numeric_limits<double>::infinity();
    for (int d = 0; d < 4; ++d) {
      const double value = worse_half([&](int t) { return rel[t][d] / std::clamp(rel[t][(d + 2) % 4], 1e-9, 1.0); });
      if (value < best) {
        best = value;
        weakest[i] = DirectionalSharpness::kDegrees[d];
      }
    }
    raw[i] = best;
  }
  const double median_raw = Quantile(raw, 0.5);
  for (std::size_t i = 0; i < n; ++i) {
    FrameQuality& q = out[i];
    const FrameMeasures& m = measures[i];
    q.frame = ids[i];
    q.niqe = m.niqe;
    q.niqe_norm = hi > lo ? (m.niqe - lo) / (hi - lo) : 0.0;  // min-max over the flight, as the paper
    q.sharpness = m.sharpness.Rms();
    q.relative_sharpness = median_raw > 0 ? raw[i] / median_raw : 1.0;
    q.weakest_direction = weakest[i];
    q.isotropy = isotropy[i];
    if (options.policy == "niqe") {
      if (q.niqe_norm > options.s_dis) q.reason = fmt::format("niqe: normalised NIQE {:.3f} > s_dis {:.3f}", q.niqe_norm, options.s_dis);
    } else {
      // Motion blur is anisotropic: a frame whose own detail is nearly the same in every
      // direction is not motion blurred, whatever its neighbours look like.
      if (q.relative_sharpness < options.relative_threshold && q.isotropy < options.isotropy_veto) {
        q.reason = fmt::format("blur: relative sharpness {:.3f} < {:.3f} at {} deg", q.relative_sharpness,
                               options.relative_threshold, q.weakest_direction);
      } else if (options.policy == "combined" && q.niqe_norm > options.s_dis &&
                 q.niqe > options.niqe_outlier_ratio * median_niqe) {
        q.reason = fmt::format("niqe_outlier: NIQE {:.3f} > {:.2f} x flight median {:.3f}", q.niqe,
                               options.niqe_outlier_ratio, median_niqe);
      }
    }
    q.keep = q.reason.empty();
  }
  return out;
}

nlohmann::json TriageMetrics(const std::vector<FrameQuality>& results, const std::vector<double>& blur_px,
                             const TriageOptions& options) {
  nlohmann::json m;
  m["policy"] = options.policy;
  m["frames"] = results.size();
  int kept = 0;
  std::map<std::string, int> by_reason;
  for (const FrameQuality& q : results) {
    if (q.keep) {
      ++kept;
    } else {
      ++by_reason[ReasonKey(q.reason)];
    }
  }
  m["kept"] = kept;
  m["dropped"] = static_cast<int>(results.size()) - kept;
  m["dropped_by_reason"] = by_reason;
  // What relative sharpness compares a frame with: the `window` frames on each side in this
  // order. RunTriage sorts by the log's timestamps; an imported dataset has them from its file
  // names (datasets/import_export.h), so a folder not named in capture order compares unrelated views.
  m["neighbours"] = {{"order", "timestamp"}, {"window", options.window}, {"reference_quantile", options.reference_quantile}};
  // Confusion counts of "dropped" against "blurred beyond the threshold".
  struct Counts {
    int frames = 0, tp = 0, fp = 0, fn = 0;
    void Add(bool blurred, bool dropped) {
      ++frames;
      tp += blurred && dropped;
      fp += !blurred && dropped;
      fn += blurred && !dropped;
    }
    nlohmann::json Json() const {
      return {{"labelled_frames", frames},
              {"blurred", tp + fn},
              {"true_drops", tp},
              {"false_drops", fp},
              {"missed", fn},
              {"precision", tp + fp > 0 ? static_cast<double>(tp) / (tp + fp) : 1.0},
              {"recall", tp + fn > 0 ? static_cast<double>(tp) / (tp + fn) : 1.0}};
    }
  } outside, all;
  int ambiguous = 0, ambiguous_dropped = 0;
  for (std::size_t i = 0; i < results.size() && i < blur_px.size(); ++i) {
    if (!std::isfinite(blur_px[i])) continue;
    const bool blurred = blur_px[i] > options.blur_threshold_px, dropped = !results[i].keep;
    all.Add(blurred, dropped);
    if (std::abs(blur_px[i] - options.blur_threshold_px) <= options.blur_band_px) {
      ++ambiguous;
      ambiguous_dropped += dropped;
    } else {
      outside.Add(blurred, dropped);
    }
  }
  if (all.frames > 0) {
    nlohmann::json gt = outside.Json();
    gt["blur_threshold_px"] = options.blur_threshold_px;
    gt["blur_band_px"] = options.blur_band_px;
    gt["ambiguous"] = {{"frames", ambiguous}, {"dropped", ambiguous_dropped}};
    gt["strict"] = all.Json();
    m["ground_truth"] = gt;
  }
  return m;
}

namespace {

std::string Svg(const std::vector<FrameQuality>& r, const TriageOptions& options) {
  ChartPanel niqe, sharp;
  niqe.title = "normalised NIQE (policy niqe drops above s_dis)";
  niqe.threshold = options.s_dis, niqe.y_min = 0, niqe.y_max = 1;
  sharp.title = "relative sharpness (drops below threshold)";
  sharp.threshold = options.relative_threshold, sharp.y_min = 0, sharp.y_max = 1.5;
  ChartSeries niqe_line, sharp_line;
  for (std::size_t i = 0; i < r.size(); ++i) {
    const double sharpness = std::min(1.5, r[i].relative_sharpness);
    niqe_line.x.push_back(double(i)), niqe_line.y.push_back(r[i].niqe_norm);
    sharp_line.x.push_back(double(i)), sharp_line.y.push_back(sharpness);
    if (!r[i].keep) {
      const std::string title = fmt::format("frame {}: {}", r[i].frame, r[i].reason);
      niqe.markers.push_back({double(i), r[i].niqe_norm, title});
      sharp.markers.push_back({double(i), sharpness, title});
    }
  }
  niqe.series.push_back(std::move(niqe_line));
  sharp.series.push_back(std::move(sharp_line));
  return LineChartSvg({niqe, sharp},
                      fmt::format("frame in timestamp order (relative sharpness against the {} frames on each side), {} "
                                  "frames; red: dropped ({} policy)",
                                  options.window, r.size(), options.policy));
}

}  // namespace

void WriteTriageOutputs(const std::filesystem::path& out_dir, const std::vector<FrameQuality>& results,
                        const TriageOptions& options, const nlohmann::json& metrics) {
  std::filesystem::create_directories(out_dir);
  std::string csv = "frame,niqe,niqe_norm,sharpness,relative_sharpness,keep,reason\n";
  std::string keep;
  for (const FrameQuality& q : results) {
    csv += fmt::format("{},{:.6f},{:.6f},{:.6f},{:.6f},{},\"{}\"\n", q.frame, q.niqe, q.niqe_norm, q.sharpness,
                       q.relative_sharpness, q.keep ? 1 : 0, q.reason);
    if (q.keep) keep += fmt::format("{}\n", q.frame);
  }
  WriteFileAtomic(out_dir / "quality.csv", csv);
  WriteFileAtomic(out_dir / "quality.svg", Svg(results, options));
  WriteFileAtomic(out_dir / "metrics.json", metrics.dump(2) + "\n");
  WriteFileAtomic(out_dir / "keep.txt", keep);  // last: its presence means the rest is there
}

nlohmann::json RunTriage(const TriageOptions& options, const std::filesystem::path& log_dir,
                         const std::filesystem::path& out_dir) {
  options.Check();
  const NiqeModel model = options.model.empty() ? DefaultNiqeModel() : LoadNiqeModel(options.model);
  CaptureLog log = ReadCaptureLog(log_dir);
  const std::size_t logged = log.frames.size();
  if (!options.instances.empty()) {
    std::erase_if(log.frames, [&](const CaptureFrame& f) {
      return std::find(options.instances.begin(), options.instances.end(), f.instance) == options.instances.end();
    });
    MAVIS_CHECK_INPUT(!log.frames.empty(), "triage: none of the {} frames of {} was taken for TriageOptions.instances {}",
                      logged, log_dir.string(), nlohmann::json(options.instances).dump());
  }
  std::stable_sort(log.frames.begin(), log.frames.end(),
                   [](const CaptureFrame& a, const CaptureFrame& b) { return a.timestamp < b.timestamp; });
  const std::size_t n = log.frames.size();
  std::vector<FrameMeasures> measures(n);
  Progress progress("triage", static_cast<std::int64_t>(n));
  ParallelFor(n, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const std::filesystem::path path = FrameImagePath(log_dir, log.frames[i]);
      measures[i] = MeasureFrame(ReadImage(path), options, model, path.string());
      progress.Add();
    }
  });
  progress.Finish();
  std::vector<int> ids;
  std::vector<double> blur;
  for (const CaptureFrame& f : log.frames) {
    ids.push_back(f.id);
    blur.push_back(f.blur_px);
  }
  const std::vector<FrameQuality> results = DecideTriage(ids, measures, options);
  std::vector<std::size_t> dropped;
  for (std::size_t i = 0; i < n; ++i)
    if (!results[i].keep) dropped.push_back(i);
  const std::size_t thumbs = std::min<std::size_t>(dropped.size(), options.thumbnails);
  if (thumbs > 0) std::filesystem::create_directories(out_dir / "thumbs");
  ParallelFor(thumbs, [&](std::size_t begin, std::size_t end) {
    for (std::size_t k = begin; k < end; ++k) {
      const std::size_t i = dropped[k * dropped.size() / thumbs];
      const cv::Mat image = ReadImage(FrameImagePath(log_dir, log.frames[i]), 1 /* cv::IMREAD_COLOR */);
      const double scale = std::min(1.0, double(options.thumbnail_width) / image.cols);
      cv::Mat thumb;
      cv::resize(image, thumb, cv::Size(), scale, scale, cv::INTER_AREA);
      WriteImage(out_dir / "thumbs" / fmt::format("{:06d}.jpg", results[i].frame), thumb);
    }
  });
  nlohmann::json metrics = TriageMetrics(results, blur, options);
  metrics["model"] = model.source;
  metrics["frames_other_instances"] = logged - n;  // not scored (TriageOptions.instances)
  WriteTriageOutputs(out_dir, results, options, metrics);
  spdlog::info("triage: kept {} of {} frames ({} policy{}), outputs in {}", metrics["kept"].get<int>(), n,
               options.policy, n < logged ? fmt::format("; {} of other instances not scored", logged - n) : "",
               out_dir.string());
  return metrics;
}

}  // namespace mavis
