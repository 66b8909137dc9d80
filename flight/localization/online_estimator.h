// The onboard estimator, fed one sensor sample at a time: the ESKF propagated at every IMU
// sample and updated from every LiDAR scan (thinned, de-skewed, registered against the prior
// map's planes inside the iterated update), with a fault check. `Localize` (a log) and the
// `fly` stage's closed loop (`FlyOptions::estimator = "eskf"`) both drive this one class.
#pragma once

#include <string>
#include <vector>

#include "capture/lidar.h"
#include "core/rigid3.h"
#include "datasets/capture_log.h"
#include "datasets/tum.h"
#include "flight/localization/localize.h"

namespace mavis {

// What one scan did to the filter.
struct ScanUpdateStats {
  EskfUpdateStats eskf;            // iterations 0: the scan did not update the filter
  double time = 0.0;               // scan end, s
  // Smallest eigenvalue of Σ n nᵀ over the matched points, divided by their count: the share of
  // the matches that constrain the worst-constrained translation (0 in a straight corridor along
  // its axis, 1/3 in a box).
  double weakest_constraint = 0.0;
  double correction_m = 0.0;       // |δp| of the update (posterior ⊖ prior)
  double correction_deg = 0.0;     // |δθ| of the update
};

class OnlineEstimator {
 public:
  // Starts at `initial` at time t0 with P₀ from options' init_sigma_*. `map` must outlive it.
  OnlineEstimator(const LocalizationOptions& options, const PlaneMap& map, const Rigid3d& body_from_lidar, double t0,
                  const NominalState& initial);

  // One IMU step to sample.timestamp: the mean of the previous and this sample (trapezoid);
  // a sample not after time() only becomes the previous one.
  void Propagate(const ImuSample& sample);
  // Propagates to frame.end_time (holding the last IMU sample) and updates from the scan
  // (points in the LiDAR frame at their own times). A scan ending before time() (by more than 1 ns) is ignored
  // (stats.eskf.iterations 0). Updates the fault state.
  ScanUpdateStats Update(const LidarFrame& frame);

  double time() const { return time_; }
  const NominalState& state() const { return filter_.state(); }
  const Matrix15d& covariance() const { return filter_.covariance(); }
  // 1σ bounds: the largest of the position block's, m; of the attitude block's, degrees.
  double PositionSigma() const;
  double AttitudeSigmaDeg() const;

  // Why the estimate is no longer to be trusted (empty: it is): the first of the
  // LocalizationOptions::fault_* bounds crossed. Sticky; the filter itself runs on unchanged, so
  // a log is filtered alike with or without it, and a mission decides what to do (hold or land).
  const std::string& fault() const { return fault_; }
  double fault_time() const { return fault_time_; }

 private:
  void CheckFaults(const ScanUpdateStats& stats);
  void SetFault(std::string reason);

  LocalizationOptions options_;
  const PlaneMap& map_;
  Rigid3d body_from_lidar_;
  Eskf filter_;
  double time_;
  bool have_sample_ = false;
  ImuSample last_{};
  std::vector<TimedPose> since_update_;  // propagated poses since the last update (de-skewing)
  double last_matched_time_;             // end of the last scan that updated the filter
  int degenerate_scans_ = 0;             // consecutive
  std::string fault_;
  double fault_time_ = 0.0;
};

}  // namespace mavis
