#include "flight/localization/eskf.h"

#include <Eigen/Cholesky>

#include "core/error.h"

namespace mavis {
namespace {

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

Eigen::Quaterniond ExpSo3(const Eigen::Vector3d& phi) {
  const double angle = phi.norm();
  if (angle < 1e-12) return Eigen::Quaterniond(1.0, 0.5 * phi.x(), 0.5 * phi.y(), 0.5 * phi.z()).normalized();
  return Eigen::Quaterniond(Eigen::AngleAxisd(angle, phi / angle));
}

Eigen::Vector3d LogSo3(const Eigen::Quaterniond& q) {
  const Eigen::AngleAxisd aa(q.normalized());
  double angle = aa.angle();
  if (angle > M_PI) angle -= 2 * M_PI;  // shortest rotation
  return aa.axis() * angle;
}

// Right Jacobian of SO(3): Exp(φ + δ) ≈ Exp(φ)·Exp(J_r(φ)·δ).
Eigen::Matrix3d RightJacobian(const Eigen::Vector3d& phi) {
  const double angle = phi.norm();
  const Eigen::Matrix3d k = Skew(phi);
  if (angle < 1e-6) return Eigen::Matrix3d::Identity() - 0.5 * k;
  const double a2 = angle * angle;
  return Eigen::Matrix3d::Identity() - (1 - std::cos(angle)) / a2 * k + (angle - std::sin(angle)) / (a2 * angle) * k * k;
}

}  // namespace

void EskfOptions::Check() const {
  MAVIS_CHECK_INPUT(gravity >= 0 && gravity < 20, "eskf options: gravity must be in [0, 20) m/s², got {}", gravity);
  MAVIS_CHECK_INPUT(gyro_noise_density > 0 && accel_noise_density > 0,
                    "eskf options: gyro_noise_density and accel_noise_density must be > 0, got {} and {}",
                    gyro_noise_density, accel_noise_density);
  MAVIS_CHECK_INPUT(gyro_bias_random_walk >= 0 && accel_bias_random_walk >= 0,
                    "eskf options: bias random walks must be >= 0, got {} and {}", gyro_bias_random_walk,
                    accel_bias_random_walk);
  MAVIS_CHECK_INPUT(point_sigma > 0, "eskf options: point_sigma must be > 0 m, got {}", point_sigma);
  MAVIS_CHECK_INPUT(max_iterations >= 1 && max_iterations <= 100, "eskf options: max_iterations must be in 1..100, got {}",
                    max_iterations);
  MAVIS_CHECK_INPUT(epsilon > 0, "eskf options: epsilon must be > 0, got {}", epsilon);
}

NominalState Inject(const NominalState& x, const ErrorState& dx) {
  NominalState y = x;
  y.world_from_body = (x.world_from_body * ExpSo3(dx.segment<3>(kThetaIdx))).normalized();
  y.position += dx.segment<3>(kPosIdx);
  y.velocity += dx.segment<3>(kVelIdx);
  y.gyro_bias += dx.segment<3>(kGyroBiasIdx);
  y.accel_bias += dx.segment<3>(kAccelBiasIdx);
  return y;
}

ErrorState Difference(const NominalState& a, const NominalState& b) {
  ErrorState d;
  d.segment<3>(kThetaIdx) = LogSo3(b.world_from_body.conjugate() * a.world_from_body);
  d.segment<3>(kPosIdx) = a.position - b.position;
  d.segment<3>(kVelIdx) = a.velocity - b.velocity;
  d.segment<3>(kGyroBiasIdx) = a.gyro_bias - b.gyro_bias;
  d.segment<3>(kAccelBiasIdx) = a.accel_bias - b.accel_bias;
  return d;
}

NominalState PropagateNominal(const NominalState& x, const Eigen::Vector3d& gyro, const Eigen::Vector3d& accel,
                              double dt, double gravity) {
  // The force acts at the step's mid-attitude (second order in the rotation over dt).
  NominalState y = x;
  const Eigen::Vector3d phi = (gyro - x.gyro_bias) * dt;
  const Eigen::Vector3d a_world =
      x.world_from_body * (ExpSo3(0.5 * phi) * (accel - x.accel_bias)) + Eigen::Vector3d(0, 0, -gravity);
  y.position = x.position + x.velocity * dt + 0.5 * a_world * dt * dt;
  y.velocity = x.velocity + a_world * dt;
  y.world_from_body = (x.world_from_body * ExpSo3(phi)).normalized();
  return y;
}

Matrix15d TransitionJacobian(const NominalState& x, const Eigen::Vector3d& gyro, const Eigen::Vector3d& accel,
                             double dt) {
  const Eigen::Matrix3d r = x.world_from_body.toRotationMatrix();
  const Eigen::Matrix3d i3 = Eigen::Matrix3d::Identity();
  const Eigen::Vector3d phi = (gyro - x.gyro_bias) * dt;
  const Eigen::Matrix3d half = ExpSo3(0.5 * phi).toRotationMatrix();
  const Eigen::Vector3d a = accel - x.accel_bias;
  // a_world = R·Exp(δθ)·Exp(φ/2 − J_r(φ/2)·δb_ω·dt/2)·(a − δb_a) + g, differentiated:
  const Eigen::Matrix3d da_dtheta = -r * Skew(half * a);
  const Eigen::Matrix3d da_dbg = r * half * Skew(a) * RightJacobian(0.5 * phi) * (0.5 * dt);
  const Eigen::Matrix3d da_dba = -r * half;
  Matrix15d f = Matrix15d::Identity();
  f.block<3, 3>(kThetaIdx, kThetaIdx) = ExpSo3(phi).toRotationMatrix().transpose();
  f.block<3, 3>(kThetaIdx, kGyroBiasIdx) = -RightJacobian(phi) * dt;
  f.block<3, 3>(kPosIdx, kThetaIdx) = 0.5 * da_dtheta * dt * dt;
  f.block<3, 3>(kPosIdx, kVelIdx) = i3 * dt;
  f.block<3, 3>(kPosIdx, kGyroBiasIdx) = 0.5 * da_dbg * dt * dt;
  f.block<3, 3>(kPosIdx, kAccelBiasIdx) = 0.5 * da_dba * dt * dt;
  f.block<3, 3>(kVelIdx, kThetaIdx) = da_dtheta * dt;
  f.block<3, 3>(kVelIdx, kGyroBiasIdx) = da_dbg * dt;
  f.block<3, 3>(kVelIdx, kAccelBiasIdx) = da_dba * dt;
  return f;
}

Matrix15d ProcessNoise(const EskfOptions& o, double dt) {
  // Noise densities n² integrate to n²·dt over a step (white rate/force noise on δθ and δv,
  // random walk on the biases).
  Matrix15d q = Matrix15d::Zero();
  q.block<3, 3>(kThetaIdx, kThetaIdx).diagonal().setConstant(o.gyro_noise_density * o.gyro_noise_density * dt);
  q.block<3, 3>(kVelIdx, kVelIdx).diagonal().setConstant(o.accel_noise_density * o.accel_noise_density * dt);
  q.block<3, 3>(kGyroBiasIdx, kGyroBiasIdx).diagonal().setConstant(o.gyro_bias_random_walk * o.gyro_bias_random_walk * dt);
  q.block<3, 3>(kAccelBiasIdx, kAccelBiasIdx).diagonal().setConstant(o.accel_bias_random_walk * o.accel_bias_random_walk * dt);
  return q;
}

Eskf::Eskf(const EskfOptions& options, const NominalState& initial, const Matrix15d& covariance)
    : options_(options), x_(initial), P_(covariance) {
  options_.Check();
  MAVIS_CHECK_INPUT(covariance.allFinite() && covariance.diagonal().minCoeff() > 0,
                    "eskf: the initial covariance must be finite with a positive diagonal");
}

void Eskf::Propagate(const Eigen::Vector3d& gyro, const Eigen::Vector3d& accel, double dt) {
  if (dt <= 0) return;
  const Matrix15d f = TransitionJacobian(x_, gyro, accel, dt);
  x_ = PropagateNominal(x_, gyro, accel, dt, options_.gravity);
  P_ = f * P_ * f.transpose() + ProcessNoise(options_, dt);
  P_ = 0.5 * (P_ + P_.transpose());
}

EskfUpdateStats Eskf::Update(const Linearizer& linearize, int min_count) {
  EskfUpdateStats stats;
  const double w = 1.0 / (options_.point_sigma * options_.point_sigma);
  const Matrix15d p_inv = P_.ldlt().solve(Matrix15d::Identity());
  NominalState x = x_;
  Matrix15d a = p_inv;
  ErrorState step = ErrorState::Zero();
  for (int it = 0; it < options_.max_iterations; ++it) {
    const MeasurementSystem sys = linearize(x.Pose());
    if (sys.count < min_count) break;  // keep the last accepted iterate
    stats.iterations = it + 1;
    stats.correspondences = sys.count;
    stats.rms_residual = std::sqrt(sys.cost / sys.count);
    // MAP step of the iterated EKF from iterate x: minimise ‖(x ⊖ x̂) + δ‖²_{P⁻¹} + ‖r + Jδ‖²/σ².
    const ErrorState from_prior = Difference(x, x_);
    a = p_inv;
    a.topLeftCorner<6, 6>() += w * sys.hessian;
    ErrorState b = -(p_inv * from_prior);
    b.head<6>() -= w * sys.gradient;
    step = a.ldlt().solve(b);
    x = Inject(x, step);
    const double norm = std::hypot(step.segment<3>(kThetaIdx).norm() * 180.0 / M_PI, step.segment<3>(kPosIdx).norm() * 100.0);
    if (norm < options_.epsilon && !sys.provisional) {
      stats.converged = true;
      break;
    }
  }
  if (stats.iterations == 0) return stats;
  // Posterior covariance of the error at the last linearisation, (P⁻¹ + HᵀR⁻¹H)⁻¹ = (I − KH)P,
  // then the reset of the last injection: G = diag(I − [δθ/2]×, I).
  P_ = a.ldlt().solve(Matrix15d::Identity());
  Matrix15d g = Matrix15d::Identity();
  g.block<3, 3>(kThetaIdx, kThetaIdx) -= 0.5 * Skew(step.segment<3>(kThetaIdx));
  P_ = g * P_ * g.transpose();
  P_ = 0.5 * (P_ + P_.transpose());
  x_ = x;
  return stats;
}

}  // namespace mavis
