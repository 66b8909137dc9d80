#include "flight/mission/mission.h"

#include <algorithm>
#include <cmath>
#include <functional>

#include <spdlog/spdlog.h>

#include "capture/rig.h"
#include "core/error.h"
#include "core/log.h"
#include "core/stats.h"
#include "flight/control/flight_sim.h"

namespace mavis {
namespace {

double WrapAngle(double a) { return std::remainder(a, 2 * M_PI); }

// Distance from `p` to the nearest blocked voxel (metres, searched up to 0.5 m; 0 when `p` is blocked).
double VoxelClearance(const VoxelMap& map, const Eigen::Vector3d& p) {
  const double r = map.resolution();
  const int k = static_cast<int>(std::ceil(0.5 / r));
  double best = 0.5;
  for (int x = -k; x <= k; ++x)
    for (int y = -k; y <= k; ++y)
      for (int z = -k; z <= k; ++z) {
        const double d = r * std::sqrt(static_cast<double>(x * x + y * y + z * z));
        if (d < best && map.Blocked(Eigen::Vector3d(p + r * Eigen::Vector3d(x, y, z)))) best = d;
      }
  return best;
}

// A rest-to-rest spline along the polyline `points` (collinear control points on each straight piece,
// so the curve stays on the polyline), its Δt stretched until velocity, acceleration and jerk are
// within the limits. The fallback for legs the optimiser fails on: short legs between points one voxel
// from the inflation, where its curve grazes a corner the straight line misses.
UniformBspline PolylineSpline(const std::vector<Eigen::Vector3d>& points, const TrajectoryOptions& o) {
  const double spacing = 0.1;
  std::vector<Eigen::Vector3d> q(3, points.front());
  for (std::size_t i = 1; i < points.size(); ++i) {
    const Eigen::Vector3d& a = points[i - 1];
    const Eigen::Vector3d& b = points[i];
    const int k = std::max(1, static_cast<int>(std::ceil((b - a).norm() / spacing)));
    for (int j = 1; j <= k; ++j) q.push_back(a + (b - a) * (static_cast<double>(j) / k));
    if (i + 1 < points.size()) q.push_back(b);  // a corner: the curve comes to rest on it
  }
  q.push_back(points.back());
  q.push_back(points.back());
  double dt = spacing / o.max_velocity;
  for (int k = 0; k < 8; ++k) {
    const Eigen::Vector3d m = UniformBspline(q, dt).MaxDerivatives();
    const double ratio = std::max({m[0] / o.max_velocity, std::sqrt(m[1] / o.max_acceleration),
                                   std::cbrt(m[2] / o.max_jerk)});
    if (ratio <= 1.0) break;
    dt *= ratio * 1.01;
  }
  return UniformBspline(q, dt);
}

}  // namespace

double FacingYaw(const SiteInstance& instance, const Eigen::Vector3d& p) {
  if (instance.label == Label::kWall) return std::atan2(-instance.normal.y(), -instance.normal.x());
  const Eigen::Vector2d d = instance.centre.head<2>() - p.head<2>();
  return d.norm() > 1e-6 ? std::atan2(d.y(), d.x()) : 0.0;
}

Vehicle::Vehicle(const FlyOptions& o, const Eigen::Vector3d& start, double yaw, const Lidar* lidar, const PlaneMap* map)
    : options_(o), quad_(o.quadrotor), tracker_(o.tracker), yaw_ref_(yaw), end_(start) {
  quad_.Reset(start, yaw);
  record_every_ = std::max(1, static_cast<int>(std::lround(o.quadrotor.rate / o.record_rate)));
  if (o.estimator != "eskf") return;
  MAVIS_CHECK_INPUT(lidar && map, "fly: the eskf estimator needs the LiDAR and the prior map's planes");
  lidar_ = lidar;
  imu_ = std::make_unique<ImuModel>(o.imu);
  imu_every_ = static_cast<int>(std::lround(o.quadrotor.rate / o.imu.rate));
  NominalState initial;  // at rest at the start, displaced by localization.init_error_* (0 by default)
  initial.world_from_body = quad_.state().Attitude();
  initial.position = start;
  estimator_ = std::make_unique<OnlineEstimator>(o.localization, *map, BodyFromLidar(), 0.0,
                                                 PerturbInitialState(initial, o.localization));
  estimator_->Propagate(imu_->Measure(0.0, quad_.SpecificForce(), Eigen::Vector3d::Zero()));  // at rest
  recent_.push_back({0.0, Rigid3d(quad_.state().Attitude(), quad_.state().position)});
  imu_attitude_ = quad_.state().Attitude();
}

Eigen::Vector3d Vehicle::believed_position() const {
  return estimator_ ? estimator_->state().position : quad_.state().position;
}

QuadrotorState Vehicle::Odometry() const {
  if (!estimator_) return quad_.state();
  QuadrotorState odom = quad_.state();  // thrust and wind are not the tracker's to read
  const NominalState& x = estimator_->state();
  const Eigen::Matrix3d r = x.world_from_body.toRotationMatrix();
  odom.position = x.position;
  odom.velocity = x.velocity;
  // R = Rz(ψ) Ry(θ) Rx(φ).
  odom.yaw = std::atan2(r(1, 0), r(0, 0));
  odom.pitch = std::asin(std::clamp(-r(2, 0), -1.0, 1.0));
  odom.roll = std::atan2(r(2, 1), r(2, 2));
  return odom;
}

void Vehicle::StepAt(const ReferenceState& ref, const Eigen::Vector3d& feedforward) {
  if (step_ % record_every_ == 0) {
    times_.push_back(time());
    reference_.push_back(Rigid3d(ReferenceAttitude(ref, options_.quadrotor.gravity), ref.position));
    flown_.push_back(Rigid3d(quad_.state().Attitude(), quad_.state().position));
    if (estimator_) estimated_.push_back(estimator_->state().Pose());
  }
  quad_.Step(tracker_.Command(Odometry(), ref, feedforward));
  ++step_;
  max_speed_ = std::max(max_speed_, quad_.state().velocity.norm());
  if (estimator_) Sense();
}

void Vehicle::Sense() {
  const double t = time();
  recent_.push_back({t, Rigid3d(quad_.state().Attitude(), quad_.state().position)});
  if (step_ % imu_every_ == 0) {
    // The rate as the mean over the sample period (a delta angle): the model's body rate jumps
    // with every step's attitude command, and its value at the sample instant reads ~3 % low
    // against the rotation actually made, which integrates into degrees over a turn.
    const Eigen::Quaterniond q = quad_.state().Attitude();
    Eigen::AngleAxisd delta(imu_attitude_.conjugate() * q);
    if (delta.angle() > M_PI) delta.angle() -= 2 * M_PI;
    imu_attitude_ = q;
    estimator_->Propagate(imu_->Measure(t, quad_.SpecificForce(), delta.axis() * (delta.angle() * options_.imu.rate)));
  }
  const double period = 1.0 / lidar_->options().frame_rate;
  if (t + 1e-9 < scan_start_ + period) return;
  std::vector<double> times;
  std::vector<Rigid3d> poses;
  const Rigid3d body_from_lidar = BodyFromLidar();
  for (const TimedPose& p : recent_) {
    times.push_back(p.timestamp);
    poses.push_back(p.pose * body_from_lidar);
  }
  LidarFrame frame = lidar_->Scan(Trajectory(std::move(times), std::move(poses)), scan_start_);
  if (options_.lidar_dropout_start >= 0 && scan_start_ >= options_.lidar_dropout_start &&
      scan_start_ < options_.lidar_dropout_start + options_.lidar_dropout_seconds) {
    frame.points.clear();
    frame.times.clear();
  }
  updates_.push_back(estimator_->Update(frame));
  covariance_times_.push_back(estimator_->time());
  covariance_.push_back(estimator_->covariance().topLeftCorner<6, 6>());
  scan_start_ += period;
  recent_.erase(recent_.begin(), recent_.end() - 1);  // the next frame starts here
}

void Vehicle::Fly(const UniformBspline& spline, const std::function<double(const Eigen::Vector3d&)>& desired_yaw,
                  double min_settle, double max_settle, double hold) {
  const double rate = options_.quadrotor.rate, duration = spline.Duration();
  const double lead = options_.quadrotor.attitude_time_constant;
  double settled = -1.0;  // when the yaw was reached at the end
  for (int k = 0; !fault_pending(); ++k) {
    const double t = k / rate;
    ReferenceState ref;
    spline.Evaluate(std::min(t, duration), &ref.position, &ref.velocity, &ref.acceleration);
    const double want = desired_yaw(ref.position);
    const double turn = WrapAngle(want - yaw_ref_);
    const double max_turn = options_.max_yaw_rate / rate;
    yaw_ref_ = WrapAngle(yaw_ref_ + std::clamp(turn, -max_turn, max_turn));
    ref.yaw = yaw_ref_;
    if (settled < 0 && t > duration + min_settle && (std::abs(turn) < 1e-3 || t > duration + max_settle))
      settled = t;
    if (settled >= 0 && t >= settled + hold) break;
    Eigen::Vector3d ff;
    Eigen::Vector3d p_ahead;
    spline.Evaluate(std::min(t + lead, duration), &p_ahead, nullptr, &ff);
    StepAt(ref, ff);
    end_ = ref.position;
  }
}

void Vehicle::Hover(double seconds) {
  ReferenceState ref;
  ref.position = believed_position();
  ref.yaw = yaw_ref_;
  const long steps = std::lround(seconds * options_.quadrotor.rate);
  for (long k = 0; k < steps; ++k) StepAt(ref, Eigen::Vector3d::Zero());
  end_ = ref.position;
}

void PlannerLog::Add(bool ok, const TrajectoryStats& s, const TrajectoryOptions& o) {
  ms.push_back(s.t_generate_ms + s.t_optimize_ms + s.t_astar_ms);
  if (!ok) {
    ++failures;
    return;
  }
  rebounds += s.rebounds;
  max_velocity_ratio = std::max(max_velocity_ratio, s.max_derivatives.x() / o.max_velocity);
  max_acceleration_ratio = std::max(max_acceleration_ratio, s.max_derivatives.y() / o.max_acceleration);
}

nlohmann::json PlannerLog::ToJson() const {
  return {{"plans", ms.size()},
          {"failures", failures},
          {"fallbacks", fallbacks},
          {"unreachable", unreachable},
          {"median_ms", Quantile(ms, 0.5)},
          {"max_ms", ms.empty() ? 0.0 : *std::max_element(ms.begin(), ms.end())},
          {"rebounds", rebounds},
          {"max_velocity_ratio", max_velocity_ratio},
          {"max_acceleration_ratio", max_acceleration_ratio}};
}

namespace {

TrajectoryOptions WithSpeed(TrajectoryOptions o, double speed) {
  o.max_velocity = speed;
  return o;
}

Eigen::Vector3d StartOf(const PlannedScan& first) {
  return first.has_transit_start ? first.transit_start : first.path.waypoints.front().position;
}

}  // namespace

Mission::Mission(const FlyOptions& options, std::vector<const PlannedScan*> scans, const Lidar& lidar, VoxelMap world,
                 double fps, const PlaneMap* planes)
    : options_(options),
      scans_(std::move(scans)),
      lidar_(lidar),
      fps_(fps),
      world_(std::move(world)),
      task_map_(world_.resolution()),
      transit_options_(WithSpeed(options.trajectory, options.transit_speed)),
      scan_options_(WithSpeed(options.trajectory, options.scan_speed)),
      transit_planner_(transit_options_),
      scan_planner_(scan_options_),
      vehicle_(options, StartOf(*scans_.at(0)), FacingYaw(scans_.at(0)->instance, StartOf(*scans_.at(0))), &lidar,
               planes) {}

void Mission::Run() {
  Progress progress("fly", static_cast<std::int64_t>(scans_.size()));
  while (state_ != State::kDone) {
    const std::size_t finished = instances_.size();
    state_ = Step();
    if (instances_.size() > finished) progress.Add();
  }
  progress.Finish();
}

Mission::State Mission::Step() {
  if (vehicle_.fault_pending() && state_ != State::kHold) {
    // The instance being flown ends where the fault stopped it (a scan stopped mid-way has recorded itself).
    if (!record_.is_null()) FinishInstance(false, "estimator fault");
    return State::kHold;
  }
  switch (state_) {
    case State::kNextInstance: return BeginInstance();
    case State::kApproach: return Approach();
    case State::kExplore: return Explore();
    case State::kReturn: return Return();
    case State::kScan: return Scan();
    case State::kHold: return Hold();
    case State::kLand: return Land();
    case State::kDone: break;
  }
  return State::kDone;
}

// Check&Replan of the next instance's scan path against the world model.
Mission::State Mission::BeginInstance() {
  if (next_ >= scans_.size()) return State::kDone;
  current_ = scans_[next_++];
  const SiteInstance& inst = current_->instance;
  record_ = {{"id", inst.id}, {"class", LabelName(inst.label)}, {"D", current_->distance}};
  path_ = current_->path;
  const std::size_t planned_waypoints = path_.waypoints.size();
  int moved = 0, dropped = 0;
  const bool replan_ok = CheckAndReplan(world_, &path_, &astar_, {}, &moved, &dropped);
  record_["check_and_replan"] = {{"ok", replan_ok}, {"waypoints_planned", planned_waypoints},
                                 {"waypoints", path_.waypoints.size()}, {"moved", moved}, {"dropped", dropped}};
  return State::kApproach;
}

// The transit to the scan entry (mapped).
Mission::State Mission::Approach() {
  if (path_.waypoints.empty() || !GoTo(path_.waypoints.front().position, current_->instance))
    return FinishInstance(false, "no way to its scan path");
  return State::kExplore;
}

// Exploration (Alg. 2) on arrival: α of the instance's neighbourhood in the task map; while
// α < τ, fly the attempt's goals (a new height each attempt, nearest goal first).
Mission::State Mission::Explore() {
  const SiteInstance& inst = current_->instance;
  const Eigen::AlignedBox3d region =
      ExplorationRegion(inst, current_->distance, current_->h_min, current_->h_max, options_.exploration);
  double alpha = ExplorationRate(task_map_, region);
  const double alpha_on_arrival = alpha;
  int attempts = 0, goals_flown = 0, goals_skipped = 0;
  while (options_.explore && alpha < options_.exploration.tau && attempts < options_.max_exploration_attempts &&
         !vehicle_.fault_pending()) {
    std::vector<Eigen::Vector3d> goals =
        ExplorationGoals(inst, current_->distance, current_->h_min, current_->h_max, attempts, options_.exploration);
    ++attempts;
    while (!goals.empty() && alpha < options_.exploration.tau && !vehicle_.fault_pending()) {
      auto it = std::min_element(goals.begin(), goals.end(), [&](const auto& a, const auto& b) {
        return (a - vehicle_.end()).squaredNorm() < (b - vehicle_.end()).squaredNorm();
      });
      const Eigen::Vector3d goal = *it;
      goals.erase(it);
      if (world_.Blocked(goal) || !GoTo(goal, inst)) {
        ++goals_skipped;
        continue;
      }
      ++goals_flown;
      alpha = ExplorationRate(task_map_, region);
    }
  }
  record_["exploration"] = {{"alpha_on_arrival", alpha_on_arrival}, {"alpha", alpha},
                            {"explored", attempts > 0},         {"attempts", attempts},
                            {"goals_flown", goals_flown},       {"goals_skipped", goals_skipped}};
  return State::kReturn;
}

Mission::State Mission::Return() {
  if (!GoTo(path_.waypoints.front().position, current_->instance))
    return FinishInstance(false, "no way back to its scan path after exploring");
  return State::kScan;
}

// The scan at scan speed, one Plan&MoveToGoal per leg, stopping at each waypoint: the optimiser
// has no term that holds a curve on intermediate waypoints, so one spline through a whole sweep
// shrinks it (its smoothness cost pulls the rows together) and loses coverage.
Mission::State Mission::Scan() {
  const SiteInstance& inst = current_->instance;
  const double scan_begin = vehicle_.time();
  const std::size_t scan_first_sample = vehicle_.times().size();
  // Columns face the axis all along; walls fly each leg at the yaw of the waypoint it ends at, and a
  // waypoint turned off the normal (a view behind clutter) is held for a frame period.
  auto facing = [&inst](const Eigen::Vector3d& p) { return FacingYaw(inst, p); };
  const double view_hold = 1.0 / fps_ + 0.1;
  UniformBspline spline;
  int legs_failed = 0;
  nlohmann::json failed_legs = nlohmann::json::array();
  std::size_t legs_flown = 0;
  for (std::size_t i = 1; i < path_.waypoints.size() && !vehicle_.fault_pending(); ++i, ++legs_flown) {
    const Eigen::Vector3d& w = path_.waypoints[i].position;
    std::function<double(const Eigen::Vector3d&)> yaw = facing;
    double hold = 0.0;
    if (inst.label == Label::kWall) {
      const double want = path_.waypoints[i].yaw;
      yaw = [want](const Eigen::Vector3d&) { return want; };
      if (std::abs(WrapAngle(want - FacingYaw(inst, w))) > 1e-2) hold = view_hold;
    }
    if (PlanLeg(scan_planner_, scan_options_, scan_log_, w, &spline, &failed_legs))
      vehicle_.Fly(spline, yaw, 0.1, 6.0, hold);
    else
      ++legs_failed;
  }
  const double scan_end = vehicle_.time();
  MapLidar(scan_first_sample, options_.scan_lidar_period);
  windows_.push_back({scan_begin, scan_end, inst.id});
  scan_spans_.emplace_back(scan_begin, scan_end);
  record_["scan"] = {{"start", scan_begin},
                     {"end", scan_end},
                     {"legs", path_.waypoints.size() - 1},
                     {"legs_failed", legs_failed},
                     {"legs_fallback", static_cast<int>(failed_legs.size()) - legs_failed},
                     {"failed_legs", failed_legs},
                     {"length", path_.Length()}};
  if (legs_flown + 1 < path_.waypoints.size()) record_["scan"]["interrupted_after_legs"] = legs_flown;
  return FinishInstance(true);
}

Mission::State Mission::FinishInstance(bool scanned, const char* why) {
  record_["scanned"] = scanned;
  if (why) spdlog::warn("fly: instance {}: {}, skipped", current_->instance.id, why);
  instances_.push_back(std::move(record_));
  record_ = nlohmann::json();
  return State::kNextInstance;
}

// An estimator fault: hover on the estimate (dead reckoning on the IMU) instead of flying on.
Mission::State Mission::Hold() {
  vehicle_.AnswerFault();
  const OnlineEstimator& e = *vehicle_.estimator();
  const Eigen::Vector3d p = vehicle_.believed_position();
  fault_ = {{"reason", e.fault()},
            {"time", e.fault_time()},
            {"action", options_.fault_action},
            {"position", {p.x(), p.y(), p.z()}},
            {"position_sigma", e.PositionSigma()},
            {"instances_left", scans_.size() - next_}};
  spdlog::warn("fly: estimator fault at {:.1f} s: {}; {}", e.fault_time(), e.fault(), options_.fault_action);
  vehicle_.Hover(options_.fault_hold_seconds);
  return options_.fault_action == "land" ? State::kLand : State::kDone;
}

// Straight down at land_speed to just above the first blocked voxel (the floor's inflation).
Mission::State Mission::Land() {
  Eigen::Vector3d target = vehicle_.end();
  const double r = world_.resolution();
  while (target.z() > world_.Extent().min().z() && !world_.Blocked(Eigen::Vector3d(target - Eigen::Vector3d(0, 0, r))))
    target.z() -= r;
  fault_["landed_at"] = {target.x(), target.y(), target.z()};
  if ((target - vehicle_.end()).norm() > 0.05) {
    TrajectoryOptions o = scan_options_;
    o.max_velocity = options_.land_speed;
    const double yaw = vehicle_.yaw_reference();
    vehicle_.Fly(PolylineSpline({vehicle_.end(), target}, o), [yaw](const Eigen::Vector3d&) { return yaw; });
  }
  return State::kDone;
}

void Mission::MapLidar(std::size_t from, double period) {
  const std::vector<double>& times = vehicle_.times();
  if (times.size() < from + 2) return;
  const Rigid3d body_from_lidar = BodyFromLidar();
  std::vector<double> t(times.begin() + from, times.end());
  std::vector<Rigid3d> flown, believed;
  for (std::size_t i = from; i < times.size(); ++i) {
    flown.push_back(vehicle_.flown()[i] * body_from_lidar);
    believed.push_back(vehicle_.estimated()[i] * body_from_lidar);
  }
  // The sensor moves with the truth; its returns land in the maps where the vehicle believes it is.
  const Trajectory world_from_lidar(t, std::move(flown)), believed_from_lidar(std::move(t), std::move(believed));
  const double frame_period = 1.0 / lidar_.options().frame_rate;
  period = std::max(period, frame_period);
  std::vector<Eigen::Vector3d> returns, hits;
  for (double t0 = world_from_lidar.start_time(); t0 + frame_period <= world_from_lidar.end_time() + 1e-9;
       t0 += period) {
    const LidarFrame frame = lidar_.Scan(world_from_lidar, t0);
    returns.clear();
    hits.clear();
    const Eigen::Vector3d origin = believed_from_lidar.Sample(t0 + frame_period / 2).translation;
    for (std::size_t i = 0; i < frame.size(); i += options_.lidar_ray_stride) {
      returns.push_back(believed_from_lidar.Sample(frame.times[i]) * frame.points[i].cast<double>());
      if ((returns.back() - origin).norm() <= options_.exploration.max_range) hits.push_back(returns.back());
    }
    UpdateTaskMap(&task_map_, origin, returns, options_.exploration);
    world_.AddObstacles(hits, options_.inflation);
    ++lidar_frames_used_;
  }
}

bool Mission::PlanLeg(TrajectoryOptimizer& planner, const TrajectoryOptions& o, PlannerLog& log,
                      const Eigen::Vector3d& goal, UniformBspline* spline, nlohmann::json* failed) {
  TrajectoryStart s;
  s.position = vehicle_.end();
  TrajectoryStats stats;
  const bool ok = planner.PlanToGoal(world_, s, goal, spline, &stats);
  log.Add(ok, stats, o);
  if (ok) return true;
  std::vector<Eigen::Vector3d> line{s.position, goal};
  const bool straight_blocked = world_.SegmentBlocked(s.position, goal);
  if (straight_blocked) {
    const AStarResult route = astar_.Search(world_, s.position, goal);
    line = route.found ? ShortcutPath(world_, route.path) : std::vector<Eigen::Vector3d>{};
  }
  log.AddFallback(!line.empty());
  if (failed) {
    failed->push_back({{"from", {s.position.x(), s.position.y(), s.position.z()}},
                       {"to", {goal.x(), goal.y(), goal.z()}},
                       {"length", (goal - s.position).norm()},
                       {"straight_blocked", straight_blocked},
                       {"clearance_from", VoxelClearance(world_, s.position)},
                       {"clearance_to", VoxelClearance(world_, goal)},
                       {"rebounds", stats.rebounds},
                       {"astar_expansions", stats.astar_expansions},
                       {"fallback", !line.empty()}});
    spdlog::debug("fly: optimiser failed on a leg: {}", failed->back().dump());
  }
  if (line.empty()) return false;
  *spline = PolylineSpline(line, o);
  return true;
}

bool Mission::GoTo(const Eigen::Vector3d& goal, const SiteInstance& face) {
  if ((goal - vehicle_.end()).norm() < 0.05) return true;
  UniformBspline spline;
  if (!PlanLeg(transit_planner_, transit_options_, transit_log_, goal, &spline, &transit_failures_)) return false;
  const std::size_t from = vehicle_.times().size();
  vehicle_.Fly(spline, [&face](const Eigen::Vector3d& p) { return FacingYaw(face, p); });
  MapLidar(from, 0.0);
  return true;
}

nlohmann::json Mission::PlannerJson() const {
  nlohmann::json j = {{"transit", transit_log_.ToJson()}, {"scan", scan_log_.ToJson()}};
  j["transit"]["failed_legs"] = transit_failures_;
  return j;
}

}  // namespace mavis
