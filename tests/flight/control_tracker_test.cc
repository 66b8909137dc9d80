#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "flight/control/flight_sim.h"
#include "flight/control/quadrotor.h"
#include "flight/control/tracker.h"

namespace mavis {
namespace {

TEST(Quadrotor, HoverHoldsWithThrustEqualToWeight) {
  QuadrotorParams params;
  params.gust_std = 0.0;
  Quadrotor quad(params);
  quad.Reset(Eigen::Vector3d(1, 2, 3), 0.4);
  AttitudeCommand hover;
  hover.yaw = 0.4;
  hover.thrust = params.mass * params.gravity;
  for (int i = 0; i < 4 * static_cast<int>(params.rate); ++i) quad.Step(hover);
  EXPECT_LT((quad.state().position - Eigen::Vector3d(1, 2, 3)).norm(), 1e-9);
  EXPECT_NEAR(quad.state().thrust, params.mass * params.gravity, 1e-9);
  EXPECT_NEAR(quad.SpecificForce().z(), params.gravity, 1e-9);
  EXPECT_NEAR(quad.state().time, 4.0, 1e-9);
}

TEST(Quadrotor, ThrustIsLimitedAndTiltAccelerates) {
  QuadrotorParams params;
  params.gust_std = 0.0;
  params.drag = 0.0;
  Quadrotor quad(params);
  quad.Reset(Eigen::Vector3d::Zero());
  AttitudeCommand full;
  full.thrust = 100 * params.mass * params.gravity;
  for (int i = 0; i < 400; ++i) quad.Step(full);
  EXPECT_NEAR(quad.state().thrust, params.max_thrust_to_weight * params.mass * params.gravity, 1e-6);
  // Pitch forward at hover thrust: accelerates along +x.
  quad.Reset(Eigen::Vector3d::Zero());
  AttitudeCommand pitch;
  pitch.pitch = 0.2;
  pitch.thrust = params.mass * params.gravity / std::cos(0.2);
  for (int i = 0; i < 400; ++i) quad.Step(pitch);
  EXPECT_GT(quad.state().velocity.x(), 1.5);
  EXPECT_NEAR(quad.state().velocity.z(), 0.0, 0.05);
}

TEST(Tracker, AttitudeFromFlatnessInvertsRotation) {
  for (double roll : {-0.3, 0.0, 0.25})
    for (double pitch : {-0.4, 0.1})
      for (double yaw : {-2.0, 0.5, 3.0}) {
        const Eigen::Vector3d z = RotationFromEuler(roll, pitch, yaw).col(2);
        double r, p;
        AttitudeFromThrustDirection(z, yaw, &r, &p);
        EXPECT_NEAR(r, roll, 1e-9);
        EXPECT_NEAR(p, pitch, 1e-9);
      }
}

TEST(Tracker, ConvergesOnAStep) {
  QuadrotorParams params;
  params.gust_std = 0.0;
  TrackerOptions tracker;
  FlightSimOptions sim;
  sim.duration = 4.0;
  const ReferenceFunction step = [](double) {
    ReferenceState r;
    r.position = Eigen::Vector3d(1.0, -0.5, 2.5);
    r.yaw = 0.3;
    return r;
  };
  // Start 1 m away: FlyReference starts at reference(0), so offset the reference after t = 0.
  const ReferenceFunction offset = [&](double t) {
    ReferenceState r = step(t);
    if (t == 0.0) r.position = Eigen::Vector3d(0, 0, 2);
    return r;
  };
  const FlightRecord record = FlyReference(offset, params, tracker, sim);
  const Eigen::Vector3d final = record.flown.back().pose.translation;
  EXPECT_LT((final - Eigen::Vector3d(1.0, -0.5, 2.5)).norm(), 0.01);
}

TEST(Tracker, TracksACircleWithinTheApeGoal) {
  QuadrotorParams params;  // default gusts and drag
  TrackerOptions tracker;
  const double radius = 3.0, speed = 2.5, omega = speed / radius;
  // Smooth start: the angular rate ramps up over 2 s so the reference starts at rest.
  const ReferenceFunction circle = [&](double t) {
    const double ramp = 2.0;
    const double phase = t < ramp ? omega * t * t / (2 * ramp) : omega * (t - ramp / 2);
    const double rate = t < ramp ? omega * t / ramp : omega;
    const double rate_dot = t < ramp ? omega / ramp : 0.0;
    ReferenceState r;
    r.position = Eigen::Vector3d(radius * std::cos(phase), radius * std::sin(phase), 2.0);
    r.velocity = radius * rate * Eigen::Vector3d(-std::sin(phase), std::cos(phase), 0);
    r.acceleration = radius * rate * rate * Eigen::Vector3d(-std::cos(phase), -std::sin(phase), 0) +
                     radius * rate_dot * Eigen::Vector3d(-std::sin(phase), std::cos(phase), 0);
    r.yaw = std::remainder(phase + M_PI, 2 * M_PI);  // facing the centre, as during a scan
    return r;
  };
  FlightSimOptions sim;
  sim.duration = 12.0;
  const FlightRecord record = FlyReference(circle, params, tracker, sim);
  const TrajectoryError e = CompareTrajectories(record.reference, record.flown);
  EXPECT_LE(e.ape_rmse, 0.05);
  EXPECT_GT(record.max_speed, 2.3);
  std::printf("circle at 2.5 m/s: APE RMSE %.4f max %.4f, RPE RMSE %.4f\n", e.ape_rmse, e.ape_max, e.rpe_rmse);
}

TEST(TrajectoryError, MatchesHandComputedValues) {
  std::vector<TimedPose> a(3), b(3);
  for (int i = 0; i < 3; ++i) {
    a[i].pose.translation = Eigen::Vector3d(i, 0, 0);
    b[i].pose.translation = Eigen::Vector3d(i, i == 1 ? 0.3 : 0.0, 0);
  }
  const TrajectoryError e = CompareTrajectories(a, b);
  EXPECT_NEAR(e.ape_max, 0.3, 1e-12);
  EXPECT_NEAR(e.ape_rmse, std::sqrt(0.09 / 3), 1e-12);
  EXPECT_NEAR(e.rpe_max, 0.3, 1e-12);
  EXPECT_NEAR(e.rpe_rmse, 0.3, 1e-12);
}

}  // namespace
}  // namespace mavis
