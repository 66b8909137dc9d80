// The triage stage: per-frame NIQE and directional sharpness relative to neighbouring frames,
// a keep/drop decision with a reason per frame, and the files later stages read (docs/quality.md).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "quality/niqe.h"
#include "quality/sharpness.h"

namespace mavis {

struct TriageOptions {
  // "niqe": the paper's rule (drop when normalised NIQE > s_dis); "relative": drop when a
  // frame is much less sharp than its neighbours in some direction; "combined": relative,
  // plus frames whose NIQE is an outlier of the flight.
  std::string policy = "combined";
  std::string model;              // NIQE model file; empty = the built-in default model
  int analysis_width = 640;       // frames are resized to this width before NIQE (0 = as stored)
  double s_dis = 0.7;             // niqe policy: threshold on min-max normalised NIQE
  // drop when the relative sharpness (detail ratio / neighbours' reference, over the same for the
  // perpendicular direction, worse-half tile mean, over the flight's median) < this in any direction
  double relative_threshold = 0.87;
  // relative and combined: never drop for blur a frame whose own anisotropy (min over directions
  // of the worse-half tile mean of its detail ratio over the perpendicular one's) is at least
  // this; motion blur is anisotropic. 1 turns the veto off for all but perfectly isotropic frames.
  double isotropy_veto = 0.9;
  int window = 7;                    // neighbours on each side forming the reference
  double reference_quantile = 0.5;   // the reference is this quantile of the neighbours' detail ratios
  double niqe_outlier_ratio = 2.0;   // combined: also drop when niqe_norm > s_dis and niqe > ratio × flight median
  double fine_sigma = 0.7;           // Gaussian (px) before the fine-scale energies, against sensor noise
  // Sharpness grid: relative sharpness is taken per tile and averaged over the worse half of
  // the tiles, so blur of part of the frame (parallax: an orbit's background) still counts.
  int tiles_x = 4, tiles_y = 3;
  double blur_threshold_px = 3.0;    // metrics: frames with blur_px above this should be dropped
  // metrics: frames with |blur_px - blur_threshold_px| <= this are ambiguous, counted apart from
  // precision and recall (the strict figures over all frames are reported as well)
  double blur_band_px = 0.5;
  // Score only the frames taken for these instances (the log's frame tags); empty: every frame.
  // A batch that flies more instances than it models triages (and so refines) only its own.
  std::vector<int> instances;
  // Dropped frames written as thumbnails (thumbs/<frame>.jpg, `thumbnail_width` px wide) for
  // the report's triage strip, evenly spread over the drops when there are more; 0: none.
  int thumbnails = 24;
  int thumbnail_width = 160;
  void Check() const;
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(TriageOptions, policy, model, analysis_width, s_dis, relative_threshold,
                                                isotropy_veto, window, reference_quantile, niqe_outlier_ratio, fine_sigma,
                                                tiles_x, tiles_y, blur_threshold_px, blur_band_px, instances,
                                                thumbnails, thumbnail_width)

// What is measured on one frame (independent of the other frames).
struct FrameMeasures {
  double niqe = 0;
  DirectionalSharpness sharpness;
};

struct FrameQuality {
  int frame = 0;
  double niqe = 0, niqe_norm = 0;
  double sharpness = 0;           // RMS gradient, grey levels per px
  double relative_sharpness = 1;  // see relative_threshold; 1 is the flight's typical frame
  double isotropy = 1;            // the frame's own anisotropy (see isotropy_veto), not in quality.csv
  int weakest_direction = 0;      // degrees, where relative_sharpness was found
  bool keep = true;
  std::string reason;             // empty when kept
};

FrameMeasures MeasureFrame(const cv::Mat& image, const TriageOptions& options, const NiqeModel& model,
                           const std::string& where = "frame");

// Decisions for frames in capture order (`ids` and `measures` in the same order): relative
// sharpness compares each frame with the `window` frames on each side in this order, so it
// must be the order the frames were taken in (RunTriage sorts by timestamp).
std::vector<FrameQuality> DecideTriage(const std::vector<int>& ids, const std::vector<FrameMeasures>& measures,
                                       const TriageOptions& options);

// frames, kept, dropped by reason, `neighbours` (the order and window relative sharpness assumed); with ground truth (finite blur_px, same order) also
// precision and recall of "dropped" against blur_px > blur_threshold_px, over the frames outside
// the ambiguous band (`ground_truth`) and over all frames (`ground_truth.strict`), plus what
// happened to the frames inside the band (`ground_truth.ambiguous`).
nlohmann::json TriageMetrics(const std::vector<FrameQuality>& results, const std::vector<double>& blur_px,
                             const TriageOptions& options);

// quality.csv, keep.txt (kept frame ids, one per line), quality.svg, each written atomically
// (RunTriage writes thumbs/ before them).
void WriteTriageOutputs(const std::filesystem::path& out_dir, const std::vector<FrameQuality>& results,
                        const TriageOptions& options, const nlohmann::json& metrics);

// The stage: reads the capture log in `log_dir`, measures every frame (of `instances`, in parallel), decides,
// writes the outputs and metrics.json to `out_dir`, returns the metrics.
nlohmann::json RunTriage(const TriageOptions& options, const std::filesystem::path& log_dir,
                         const std::filesystem::path& out_dir);

}  // namespace mavis
