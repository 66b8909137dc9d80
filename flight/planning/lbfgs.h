// Limited-memory BFGS with a weak-Wolfe line search, for the small dense problems of the
// trajectory optimiser. Hand-written: Ceres' GradientProblemSolver carries per-solve set-up
// costs that dominate at 30–300 variables and sub-millisecond budgets.
#pragma once

#include <functional>

#include <Eigen/Core>

namespace mavis {

struct LbfgsOptions {
  int memory = 8;                     // correction pairs kept
  int max_iterations = 200;
  double gradient_tolerance = 1e-5;   // stop when ‖g‖∞ ≤ tol·max(1, ‖x‖∞)
  double cost_tolerance = 1e-9;       // stop when the relative decrease of one step is below
  double armijo = 1e-4;               // sufficient decrease c1
  double wolfe = 0.9;                 // curvature c2
  int max_line_search = 40;
  void Check() const;
};

struct LbfgsSummary {
  double initial_cost = 0.0;
  double final_cost = 0.0;
  int iterations = 0;
  int evaluations = 0;
  bool converged = false;
};

// f(x, gradient) returns the cost and writes the gradient (never null).
using GradientFunction = std::function<double(const Eigen::VectorXd& x, Eigen::VectorXd* gradient)>;

LbfgsSummary MinimizeLbfgs(const GradientFunction& f, Eigen::VectorXd* x, const LbfgsOptions& options = {});

}  // namespace mavis
