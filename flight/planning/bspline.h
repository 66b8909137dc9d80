// Uniform cubic B-splines over 3D control points, and the cost terms of the paper's
// trajectory optimisation (Sec. IV-B-2) with their analytic gradients.
#pragma once

#include <vector>

#include <Eigen/Core>

namespace mavis {

class UniformBspline {
 public:
  UniformBspline() = default;
  // At least 4 control points; the curve spans t ∈ [0, (N − 3)·dt].
  UniformBspline(std::vector<Eigen::Vector3d> control_points, double dt);

  double dt() const { return dt_; }
  double Duration() const;
  const std::vector<Eigen::Vector3d>& control_points() const { return q_; }

  // Position, velocity, acceleration and jerk at t (clamped to the curve's span).
  void Evaluate(double t, Eigen::Vector3d* p, Eigen::Vector3d* v = nullptr, Eigen::Vector3d* a = nullptr,
                Eigen::Vector3d* j = nullptr) const;
  Eigen::Vector3d Position(double t) const;
  double Length(double step = 0.01) const;
  // Largest norm of the velocity, acceleration and jerk control points (bounds of the curve's).
  Eigen::Vector3d MaxDerivatives() const;

 private:
  std::vector<Eigen::Vector3d> q_;
  double dt_ = 0.1;
};

// The three control points that start a cubic B-spline at position p, velocity v, acceleration a.
void BoundaryControlPoints(const Eigen::Vector3d& p, const Eigen::Vector3d& v, const Eigen::Vector3d& a, double dt,
                           Eigen::Vector3d out[3]);

// A guide pair of the collision term: the anchor p on the obstacle surface and the unit
// direction v pointing out of the obstacle along the A* guide path.
struct AnchorPair {
  int index = 0;  // control point
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  Eigen::Vector3d v = Eigen::Vector3d::UnitX();
};

// Each cost returns its value and adds its gradient with respect to every control point to
// `gradient` (same size as q).
// J_s = Σ‖Δ²Q_i‖² + Σ‖Δ³Q_i‖²: the paper's Σ‖a_i‖² + Σ‖j_i‖² scaled by Δt⁴ and Δt⁶ so the
// weight does not change when time is re-allocated.
double SmoothnessCost(const std::vector<Eigen::Vector3d>& q, std::vector<Eigen::Vector3d>* gradient);
// J_d = w_v ΣB(v_i) + w_a ΣB(a_i) + w_j ΣB(j_i), v_i = (Q_{i+1} − Q_i)/Δt, a_i, j_i likewise, with
// B on e = ‖c‖ − c_m: 0 for e ≤ 0, e³ for e ≤ c_m, 3c_m e² − 3c_m² e + c_m³ beyond (C², as the
// paper's cubic-then-quadratic shape).
double FeasibilityCost(const std::vector<Eigen::Vector3d>& q, double dt, const Eigen::Vector3d& limits,
                       const Eigen::Vector3d& weights, std::vector<Eigen::Vector3d>* gradient);
// J_c = Σ j(c_ij), c_ij = S_f − d_ij, d_ij = (Q_i − p_ij)·v_ij: 0 for c ≤ 0, c³ for c ≤ S_f,
// 3S_f c² − 3S_f² c + S_f³ beyond (EGO-Planner's form of the paper's piecewise term).
double CollisionCost(const std::vector<Eigen::Vector3d>& q, const std::vector<AnchorPair>& pairs,
                     double safe_distance, std::vector<Eigen::Vector3d>* gradient);

}  // namespace mavis
