// Error-state Kalman filter of the MAV (paper §"MAVs Localisation"; Solà 2017, "Quaternion
// kinematics for the error-state Kalman filter"): IMU propagation of a nominal state and of the
// error covariance, iterated update from point-to-plane residuals against the prior map.
#pragma once

#include <cmath>
#include <functional>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/rigid3.h"

namespace mavis {

// Error-state layout, the paper's order: δθ (body-local rotation, R_true = R·Exp(δθ)), δp, δv
// (world), δb_ω (gyro bias), δb_a (accelerometer bias). Gravity is fixed along world −z (the
// prior map is levelled), not estimated.
inline constexpr int kThetaIdx = 0, kPosIdx = 3, kVelIdx = 6, kGyroBiasIdx = 9, kAccelBiasIdx = 12;
using ErrorState = Eigen::Matrix<double, 15, 1>;
using Matrix15d = Eigen::Matrix<double, 15, 15>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

struct EskfOptions {
  double gravity = 9.80665;  // m/s², along world −z (the simulator's value)
  // Continuous-time IMU noise, defaults: capture/imu.h's BMI088 model.
  double gyro_noise_density = 0.014 * M_PI / 180.0;   // rad/s/√Hz
  double accel_noise_density = 175e-6 * 9.80665;      // m/s²/√Hz
  double gyro_bias_random_walk = 1e-5;                // rad/s²/√Hz
  double accel_bias_random_walk = 4e-4;               // m/s³/√Hz
  // σ of one point-to-plane residual, m: 2 cm range noise, a few cm of map noise and drift, the
  // plane fit of a map voxel, and the correlation of neighbouring points (they are not independent).
  double point_sigma = 0.1;
  int max_iterations = 5;    // iterated update: at most this many linearisations per scan
  // The paper's ε: stop when ‖(δθ in degrees, δp in centimetres)‖ < ε, i.e. 0.1° / 1 mm.
  double epsilon = 0.1;

  void Check() const;  // throws InputError naming the field
};

struct NominalState {
  Eigen::Quaterniond world_from_body = Eigen::Quaterniond::Identity();
  Eigen::Vector3d position = Eigen::Vector3d::Zero();   // body origin (IMU) in world, m
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();   // world, m/s
  Eigen::Vector3d gyro_bias = Eigen::Vector3d::Zero();  // rad/s
  Eigen::Vector3d accel_bias = Eigen::Vector3d::Zero(); // m/s²

  Rigid3d Pose() const { return {world_from_body, position}; }
};

// x ⊕ δx and its inverse a ⊖ b (so that b ⊕ (a ⊖ b) = a).
NominalState Inject(const NominalState& x, const ErrorState& dx);
ErrorState Difference(const NominalState& a, const NominalState& b);

// One IMU step of the nominal state: measured rate and specific force held over dt.
NominalState PropagateNominal(const NominalState& x, const Eigen::Vector3d& gyro, const Eigen::Vector3d& accel,
                              double dt, double gravity);
// F_x = ∂(PropagateNominal(x ⊕ δx) ⊖ PropagateNominal(x))/∂δx at δx = 0, exact for this discretisation.
Matrix15d TransitionJacobian(const NominalState& x, const Eigen::Vector3d& gyro, const Eigen::Vector3d& accel,
                             double dt);
// F_w Q F_wᵀ of one step: white IMU noise and bias random walks integrated over dt.
Matrix15d ProcessNoise(const EskfOptions& options, double dt);

// Normal equations of a stacked measurement at a pose, in the (δθ, δp) error coordinates:
// hessian = JᵀJ, gradient = Jᵀr for residuals r(δ) ≈ r + J·δ (unit weight; the filter divides by σ²).
struct MeasurementSystem {
  Matrix6d hessian = Matrix6d::Zero();
  Vector6d gradient = Vector6d::Zero();
  int count = 0;        // residuals used
  double cost = 0.0;    // Σ r²
  bool provisional = false;  // a coarse linearisation (e.g. a wide outlier gate): its step never ends the iteration
  // Adds another part's normal equations (chunks of one linearisation, summed in a fixed order).
  MeasurementSystem& operator+=(const MeasurementSystem& o) {
    hessian += o.hessian, gradient += o.gradient, cost += o.cost, count += o.count;
    return *this;
  }
};
using Linearizer = std::function<MeasurementSystem(const Rigid3d& world_from_body)>;

struct EskfUpdateStats {
  int iterations = 0;
  bool converged = false;
  int correspondences = 0;   // at the last linearisation
  double rms_residual = 0.0; // m, at the last linearisation
};

class Eskf {
 public:
  Eskf(const EskfOptions& options, const NominalState& initial, const Matrix15d& covariance);

  // x ← f(x, u)·dt, P ← F P Fᵀ + F_w Q F_wᵀ.
  void Propagate(const Eigen::Vector3d& gyro, const Eigen::Vector3d& accel, double dt);
  // Iterated update: relinearise (re-find correspondences) at each iterate until the step is
  // below ε or max_iterations, then inject and reset (P ← G P Gᵀ). With fewer than
  // `min_count` residuals the state is left unchanged (stats.iterations = 0).
  EskfUpdateStats Update(const Linearizer& linearize, int min_count);

  const NominalState& state() const { return x_; }
  const Matrix15d& covariance() const { return P_; }

 private:
  EskfOptions options_;
  NominalState x_;
  Matrix15d P_;
};

}  // namespace mavis
