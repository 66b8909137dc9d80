// The mission of the `fly` stage as an explicit state machine. Per instance of the plan:
// Check&Replan of its scan path, the approach to the scan entry, exploration until α ≥ τ, the
// return to the entry, the scan; then the next instance, and done. The members are the parts a
// real MAV has: the world model (prior map + LiDAR returns) and the task map, the vehicle (the
// simulator's quadrotor, its tracker and the estimate it flies on), the planners, the camera's
// capture windows, and the recorder of what each state did.
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "capture/imu.h"
#include "capture/lidar.h"
#include "capture/scripted_capture.h"
#include "flight/control/quadrotor.h"
#include "flight/control/tracker.h"
#include "flight/localization/online_estimator.h"
#include "flight/mission/fly.h"
#include "flight/planning/astar.h"
#include "flight/planning/exploration.h"
#include "flight/planning/scan_path.h"
#include "flight/planning/trajectory_optimizer.h"
#include "flight/planning/voxel_map.h"

namespace mavis {

// One instance of plan.json with its scan path (camera poses of paths/<id>.tum).
struct PlannedScan {
  SiteInstance instance;
  double distance = 0.0;
  double h_min = 0.0, h_max = 0.0;  // its safe band (plan.json before version 3 of the stage: the global one)
  ScanPath path;
  Eigen::Vector3d transit_start = Eigen::Vector3d::Zero();
  bool has_transit_start = false;
};

// The yaw that points the camera at the instance from `p`: columns, the axis; walls, −normal.
double FacingYaw(const SiteInstance& instance, const Eigen::Vector3d& p);

// The closed loop: tracker and quadrotor stepped at the model's rate across all segments, the
// reference, the flown body and the estimate recorded at record_rate. The tracker is fed the
// vehicle's estimate of its state: the truth, or (FlyOptions::estimator "eskf") the
// OnlineEstimator fed with the simulated IMU at every imu.rate step and a LiDAR scan every frame
// period, both sensing the true motion.
class Vehicle {
 public:
  // `lidar` and `map` (the prior map's planes) are needed by, and must outlive, an "eskf" vehicle.
  Vehicle(const FlyOptions& o, const Eigen::Vector3d& start, double yaw, const Lidar* lidar = nullptr,
          const PlaneMap* map = nullptr);

  double time() const { return step_ / options_.quadrotor.rate; }
  const Eigen::Vector3d& end() const { return end_; }  // where the reference rests
  const std::vector<double>& times() const { return times_; }
  const std::vector<Rigid3d>& flown() const { return flown_; }          // truth, world_from_body
  // What the vehicle believed (flying on the truth, the truth: not stored twice).
  const std::vector<Rigid3d>& estimated() const { return estimator_ ? estimated_ : flown_; }
  const std::vector<Rigid3d>& reference() const { return reference_; }
  // The estimator's covariance of (δθ, δp) after each LiDAR update, at the scan's end (empty when
  // flying on the truth). Per scan, not per step: at 100 Hz a 5 h flight would hold 0.5 GB of them.
  const std::vector<double>& covariance_times() const { return covariance_times_; }
  const std::vector<Matrix6d>& covariance() const { return covariance_; }
  double max_speed() const { return max_speed_; }
  double yaw_reference() const { return yaw_ref_; }
  Eigen::Vector3d believed_position() const;

  const OnlineEstimator* estimator() const { return estimator_.get(); }
  const std::vector<ScanUpdateStats>& updates() const { return updates_; }
  // The estimator raised a fault that the mission has not yet answered: Fly stops at once.
  bool fault_pending() const { return estimator_ && !estimator_->fault().empty() && !fault_answered_; }
  void AnswerFault() { fault_answered_ = true; }

  // Flies `spline`, then hovers at its end until the yaw has turned to `desired_yaw` there
  // (at most `max_settle` seconds, at least `min_settle`) and then `hold` seconds more.
  void Fly(const UniformBspline& spline, const std::function<double(const Eigen::Vector3d&)>& desired_yaw,
           double min_settle = 0.3, double max_settle = 6.0, double hold = 0.0);
  // Hovers where the vehicle believes it is for `seconds`; the reference then rests there.
  void Hover(double seconds);

 private:
  // One step of the loop at `ref`: record, command from the estimate, the quadrotor, the sensors.
  void StepAt(const ReferenceState& ref, const Eigen::Vector3d& feedforward);
  void Sense();
  QuadrotorState Odometry() const;

  const FlyOptions& options_;
  Quadrotor quad_;
  Tracker tracker_;
  double yaw_ref_;
  Eigen::Vector3d end_;
  long step_ = 0;
  int record_every_ = 1;
  std::vector<double> times_;
  std::vector<Rigid3d> flown_, estimated_, reference_;
  std::vector<double> covariance_times_;
  std::vector<Matrix6d> covariance_;
  double max_speed_ = 0.0;

  // Flying on the estimate.
  const Lidar* lidar_ = nullptr;
  std::unique_ptr<OnlineEstimator> estimator_;
  std::unique_ptr<ImuModel> imu_;
  int imu_every_ = 1;                // quadrotor steps per IMU sample
  Eigen::Quaterniond imu_attitude_;  // true attitude at the last IMU sample
  double scan_start_ = 0.0;          // of the LiDAR frame being fired
  std::vector<TimedPose> recent_;    // true world_from_body since scan_start_, every step
  std::vector<ScanUpdateStats> updates_;
  bool fault_answered_ = false;
};

// Optimiser plans of one kind (transit or scan legs) and their failures.
struct PlannerLog {
  std::vector<double> ms;
  int failures = 0, rebounds = 0;
  int fallbacks = 0, unreachable = 0;  // failures flown as a polyline / with no route at all
  double max_velocity_ratio = 0.0, max_acceleration_ratio = 0.0;
  void AddFallback(bool flown) { ++(flown ? fallbacks : unreachable); }
  void Add(bool ok, const TrajectoryStats& s, const TrajectoryOptions& o);
  nlohmann::json ToJson() const;
};

class Mission {
 public:
  // kHold and kLand answer an estimator fault (FlyOptions::fault_action).
  enum class State { kNextInstance, kApproach, kExplore, kReturn, kScan, kHold, kLand, kDone };

  // `scans` in the order to fly (each outlives the mission), the camera's frame period `fps`
  // (a turned view is held one period), `lidar` the simulated sensor, `world` the world model
  // from the prior map (moved in; LiDAR returns are added as the mission flies), `planes` the
  // prior map for the "eskf" estimator (outlives the mission; unused flying on the truth).
  Mission(const FlyOptions& options, std::vector<const PlannedScan*> scans, const Lidar& lidar, VoxelMap world,
          double fps, const PlaneMap* planes = nullptr);

  // Runs the states until kDone.
  void Run();
  // One state's work; returns the next state.
  State Step();
  State state() const { return state_; }

  const Vehicle& vehicle() const { return vehicle_; }
  const VoxelMap& world() const { return world_; }
  const VoxelMap& task_map() const { return task_map_; }
  // The recorder: frames are taken in these windows (one per scan, tagged with the instance).
  const std::vector<CaptureWindow>& windows() const { return windows_; }
  const std::vector<std::pair<double, double>>& scan_spans() const { return scan_spans_; }
  // Per instance: check_and_replan, exploration, scan (as flight.json lists them).
  nlohmann::json& instances() { return instances_; }
  // flight.json's "planner" and "exploration" parts.
  nlohmann::json PlannerJson() const;
  std::size_t lidar_frames_used() const { return lidar_frames_used_; }
  // The estimator's fault and what the mission did instead of flying on (null: none).
  const nlohmann::json& fault() const { return fault_; }

 private:
  State BeginInstance();
  State Approach();
  State Explore();
  State Return();
  State Scan();
  State FinishInstance(bool scanned, const char* why = nullptr);
  State Hold();
  State Land();

  // LiDAR frames over the flown samples since `from`, one every `period` seconds (at most the
  // sensor's rate), ray cast into the task map; their returns become obstacles of the world model.
  void MapLidar(std::size_t from, double period);
  // Plan&MoveToGoal from where the reference rests: the optimised trajectory, else (the optimiser
  // failed) the straight line when it is free, else the A* route (line-of-sight shortcut), as a
  // rest-to-rest polyline at the planner's speed. False when there is no route at all. A failure
  // is described in `failed` (a JSON array, optional) and counted in `log`.
  bool PlanLeg(TrajectoryOptimizer& planner, const TrajectoryOptions& o, PlannerLog& log, const Eigen::Vector3d& goal,
               UniformBspline* spline, nlohmann::json* failed);
  // To `goal` at transit speed, facing `face` on the way, mapping the frames flown; false when
  // there is no route.
  bool GoTo(const Eigen::Vector3d& goal, const SiteInstance& face);

  const FlyOptions& options_;
  std::vector<const PlannedScan*> scans_;
  const Lidar& lidar_;
  double fps_;
  VoxelMap world_, task_map_;
  TrajectoryOptions transit_options_, scan_options_;
  TrajectoryOptimizer transit_planner_, scan_planner_;
  PlannerLog transit_log_, scan_log_;
  nlohmann::json transit_failures_ = nlohmann::json::array();
  AStar astar_;
  Vehicle vehicle_;
  std::size_t lidar_frames_used_ = 0;
  State state_ = State::kNextInstance;

  // The instance being flown.
  std::size_t next_ = 0;
  const PlannedScan* current_ = nullptr;
  ScanPath path_;
  nlohmann::json record_;

  std::vector<CaptureWindow> windows_;
  std::vector<std::pair<double, double>> scan_spans_;
  nlohmann::json instances_ = nlohmann::json::array();
  nlohmann::json fault_;
};

}  // namespace mavis
