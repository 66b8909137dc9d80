#include "flight/planning/bspline.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace mavis {

UniformBspline::UniformBspline(std::vector<Eigen::Vector3d> control_points, double dt)
    : q_(std::move(control_points)), dt_(dt) {
  MAVIS_CHECK_INPUT(q_.size() >= 4, "bspline: need at least 4 control points, got {}", q_.size());
  MAVIS_CHECK_INPUT(dt > 0, "bspline: dt must be positive, got {}", dt);
}

double UniformBspline::Duration() const { return q_.size() >= 4 ? (q_.size() - 3) * dt_ : 0.0; }

void UniformBspline::Evaluate(double t, Eigen::Vector3d* p, Eigen::Vector3d* v, Eigen::Vector3d* a,
                              Eigen::Vector3d* j) const {
  const int segments = static_cast<int>(q_.size()) - 3;
  t = std::clamp(t, 0.0, Duration());
  int k = std::min(segments - 1, static_cast<int>(t / dt_));
  const double u = t / dt_ - k;
  const Eigen::Vector3d &q0 = q_[k], &q1 = q_[k + 1], &q2 = q_[k + 2], &q3 = q_[k + 3];
  const double u2 = u * u, u3 = u2 * u, w = 1.0 - u;
  *p = (w * w * w * q0 + (3 * u3 - 6 * u2 + 4) * q1 + (-3 * u3 + 3 * u2 + 3 * u + 1) * q2 + u3 * q3) / 6.0;
  if (v) *v = (-3 * w * w * q0 + (9 * u2 - 12 * u) * q1 + (-9 * u2 + 6 * u + 3) * q2 + 3 * u2 * q3) / (6.0 * dt_);
  if (a) *a = (6 * w * q0 + (18 * u - 12) * q1 + (-18 * u + 6) * q2 + 6 * u * q3) / (6.0 * dt_ * dt_);
  if (j) *j = (-q0 + 3 * q1 - 3 * q2 + q3) / (dt_ * dt_ * dt_);
}

Eigen::Vector3d UniformBspline::Position(double t) const {
  Eigen::Vector3d p;
  Evaluate(t, &p);
  return p;
}

double UniformBspline::Length(double step) const {
  double length = 0.0;
  Eigen::Vector3d prev = Position(0.0);
  const int n = std::max(1, static_cast<int>(std::ceil(Duration() / step)));
  for (int i = 1; i <= n; ++i) {
    const Eigen::Vector3d p = Position(Duration() * i / n);
    length += (p - prev).norm();
    prev = p;
  }
  return length;
}

Eigen::Vector3d UniformBspline::MaxDerivatives() const {
  Eigen::Vector3d out = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i + 1 < q_.size(); ++i) out[0] = std::max(out[0], (q_[i + 1] - q_[i]).norm() / dt_);
  for (std::size_t i = 0; i + 2 < q_.size(); ++i)
    out[1] = std::max(out[1], (q_[i + 2] - 2 * q_[i + 1] + q_[i]).norm() / (dt_ * dt_));
  for (std::size_t i = 0; i + 3 < q_.size(); ++i)
    out[2] = std::max(out[2], (q_[i + 3] - 3 * q_[i + 2] + 3 * q_[i + 1] - q_[i]).norm() / (dt_ * dt_ * dt_));
  return out;
}

void BoundaryControlPoints(const Eigen::Vector3d& p, const Eigen::Vector3d& v, const Eigen::Vector3d& a, double dt,
                           Eigen::Vector3d out[3]) {
  // p = (Q0 + 4Q1 + Q2)/6, v = (Q2 − Q0)/(2dt), a = (Q0 − 2Q1 + Q2)/dt².
  out[1] = p - a * dt * dt / 6.0;
  out[0] = 3 * p - 2 * out[1] - v * dt;
  out[2] = 3 * p - 2 * out[1] + v * dt;
}

double SmoothnessCost(const std::vector<Eigen::Vector3d>& q, std::vector<Eigen::Vector3d>* g) {
  double cost = 0.0;
  const std::size_t n = q.size();
  for (std::size_t i = 0; i + 2 < n; ++i) {
    const Eigen::Vector3d acc = q[i + 2] - 2 * q[i + 1] + q[i];
    cost += acc.squaredNorm();
    (*g)[i] += 2 * acc;
    (*g)[i + 1] -= 4 * acc;
    (*g)[i + 2] += 2 * acc;
  }
  for (std::size_t i = 0; i + 3 < n; ++i) {
    const Eigen::Vector3d jerk = q[i + 3] - 3 * q[i + 2] + 3 * q[i + 1] - q[i];
    cost += jerk.squaredNorm();
    (*g)[i] -= 2 * jerk;
    (*g)[i + 1] += 6 * jerk;
    (*g)[i + 2] -= 6 * jerk;
    (*g)[i + 3] += 2 * jerk;
  }
  return cost;
}

namespace {

// Penalty shape shared by the feasibility and collision terms: 0, x³, then quadratic (C²).
inline double Penalty(double x, double knee, double* derivative) {
  if (x <= 0) {
    *derivative = 0;
    return 0;
  }
  if (x <= knee) {
    *derivative = 3 * x * x;
    return x * x * x;
  }
  *derivative = 6 * knee * x - 3 * knee * knee;
  return 3 * knee * x * x - 3 * knee * knee * x + knee * knee * knee;
}

}  // namespace

double FeasibilityCost(const std::vector<Eigen::Vector3d>& q, double dt, const Eigen::Vector3d& limits,
                       const Eigen::Vector3d& weights, std::vector<Eigen::Vector3d>* g) {
  static constexpr double kCoeff[3][4] = {{-1, 1, 0, 0}, {1, -2, 1, 0}, {-1, 3, -3, 1}};
  double cost = 0.0;
  const std::size_t n = q.size();
  const double scales[3] = {1.0 / dt, 1.0 / (dt * dt), 1.0 / (dt * dt * dt)};
  for (int order = 0; order < 3; ++order) {
    const double scale = scales[order];
    for (std::size_t i = 0; i + order + 1 < n; ++i) {
      Eigen::Vector3d c = Eigen::Vector3d::Zero();
      for (int k = 0; k <= order + 1; ++k) c += kCoeff[order][k] * q[i + k];
      c *= scale;
      const double norm = c.norm();
      double dp;
      const double p = Penalty(norm - limits[order], limits[order], &dp);
      if (p == 0.0) continue;
      cost += weights[order] * p;
      const Eigen::Vector3d dc = weights[order] * dp * scale / norm * c;
      for (int k = 0; k <= order + 1; ++k) (*g)[i + k] += kCoeff[order][k] * dc;
    }
  }
  return cost;
}

double CollisionCost(const std::vector<Eigen::Vector3d>& q, const std::vector<AnchorPair>& pairs,
                     double safe_distance, std::vector<Eigen::Vector3d>* g) {
  double cost = 0.0;
  for (const AnchorPair& pair : pairs) {
    const double d = (q[pair.index] - pair.p).dot(pair.v);
    double dp;
    cost += Penalty(safe_distance - d, safe_distance, &dp);
    (*g)[pair.index] -= dp * pair.v;
  }
  return cost;
}

}  // namespace mavis
