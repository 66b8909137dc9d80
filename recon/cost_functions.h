// Ceres residuals of bundle adjustment (private to recon and its tests: includes Ceres).
#pragma once

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include "core/camera.h"

namespace mavis {

// Parameter blocks: cam_from_world as one block (qw qx qy qz tx ty tz, so the Schur complement
// has one block per camera), point (3), intrinsics (fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6).
// Residual: pixel error (2).
struct ReprojectionCost {
  ReprojectionCost(double u, double v, bool single_focal) : u_(u), v_(v), single_focal_(single_focal) {}

  template <typename T>
  bool operator()(const T* pose, const T* x, const T* intr, T* residual) const {
    const T* q = pose;
    const T* t = pose + 4;
    T p[3];
    ceres::QuaternionRotatePoint(q, x, p);
    p[0] += t[0];
    p[1] += t[1];
    p[2] += t[2];
    const T xn = p[0] / p[2], yn = p[1] / p[2];
    T xd, yd;
    DistortNormalized(intr + 4, xn, yn, &xd, &yd);
    const T& fy = single_focal_ ? intr[0] : intr[1];
    residual[0] = intr[0] * xd + intr[2] - T(u_);
    residual[1] = fy * yd + intr[3] - T(v_);
    return true;
  }

  static ceres::CostFunction* Create(double u, double v, bool single_focal) {
    return new ceres::AutoDiffCostFunction<ReprojectionCost, 2, 7, 3, 12>(
        new ReprojectionCost(u, v, single_focal));
  }

 private:
  double u_, v_;
  bool single_focal_;
};

// The same residual with the camera held fixed: without the 12 intrinsics in the Jets the
// Jacobians cost half as much.
struct FixedCameraReprojectionCost {
  FixedCameraReprojectionCost(double u, double v, const double* intrinsics, bool single_focal)
      : cost_(u, v, single_focal) {
    for (int i = 0; i < 12; ++i) intrinsics_[i] = intrinsics[i];
  }

  template <typename T>
  bool operator()(const T* pose, const T* x, T* residual) const {
    T intr[12];
    for (int i = 0; i < 12; ++i) intr[i] = T(intrinsics_[i]);
    return cost_(pose, x, intr, residual);
  }

  static ceres::CostFunction* Create(double u, double v, const double* intrinsics, bool single_focal) {
    return new ceres::AutoDiffCostFunction<FixedCameraReprojectionCost, 2, 7, 3>(
        new FixedCameraReprojectionCost(u, v, intrinsics, single_focal));
  }

 private:
  ReprojectionCost cost_;
  double intrinsics_[12];
};

// The weak pose prior: rotation error (angle-axis of q * q_prior⁻¹) over its per-axis sigma and
// camera-centre error over its per-axis sigma. Parameter block: the pose as above.
struct PosePriorCost {
  PosePriorCost(const double* prior_q, const double* prior_centre, double rotation_sigma, double position_sigma)
      : rotation_sigma_(rotation_sigma), position_sigma_(position_sigma) {
    for (int i = 0; i < 4; ++i) prior_q_inv_[i] = i == 0 ? prior_q[0] : -prior_q[i];
    for (int i = 0; i < 3; ++i) prior_centre_[i] = prior_centre[i];
  }

  template <typename T>
  bool operator()(const T* pose, T* residual) const {
    const T* q = pose;
    const T* t = pose + 4;
    const T q_prior_inv[4] = {T(prior_q_inv_[0]), T(prior_q_inv_[1]), T(prior_q_inv_[2]), T(prior_q_inv_[3])};
    T dq[4];
    ceres::QuaternionProduct(q, q_prior_inv, dq);
    T aa[3];
    ceres::QuaternionToAngleAxis(dq, aa);
    const T q_inv[4] = {q[0], -q[1], -q[2], -q[3]};
    T centre[3];
    ceres::QuaternionRotatePoint(q_inv, t, centre);
    for (int i = 0; i < 3; ++i) {
      residual[i] = aa[i] / T(rotation_sigma_);
      residual[3 + i] = (-centre[i] - T(prior_centre_[i])) / T(position_sigma_);
    }
    return true;
  }

  static ceres::CostFunction* Create(const double* prior_q, const double* prior_centre, double rotation_sigma,
                                     double position_sigma) {
    return new ceres::AutoDiffCostFunction<PosePriorCost, 6, 7>(
        new PosePriorCost(prior_q, prior_centre, rotation_sigma, position_sigma));
  }

 private:
  double prior_q_inv_[4];
  double prior_centre_[3];
  double rotation_sigma_, position_sigma_;
};

}  // namespace mavis
