#include "flight/planning/lbfgs.h"

#include <cmath>
#include <limits>
#include <vector>

#include "core/error.h"

namespace mavis {

void LbfgsOptions::Check() const {
  MAVIS_CHECK_INPUT(memory >= 1, "lbfgs: memory must be >= 1, got {}", memory);
  MAVIS_CHECK_INPUT(max_iterations >= 1, "lbfgs: max_iterations must be >= 1, got {}", max_iterations);
  MAVIS_CHECK_INPUT(0 < armijo && armijo < wolfe && wolfe < 1, "lbfgs: need 0 < armijo < wolfe < 1, got {} and {}",
                    armijo, wolfe);
}

LbfgsSummary MinimizeLbfgs(const GradientFunction& f, Eigen::VectorXd* x_ptr, const LbfgsOptions& options) {
  Eigen::VectorXd& x = *x_ptr;
  const int n = static_cast<int>(x.size());
  const int m = options.memory;
  std::vector<Eigen::VectorXd> s(m, Eigen::VectorXd(n)), y(m, Eigen::VectorXd(n));
  std::vector<double> rho(m), alpha(m);
  Eigen::VectorXd g(n), g_new(n), d(n), x_new(n);
  LbfgsSummary summary;
  double cost = f(x, &g);
  summary.initial_cost = cost;
  summary.evaluations = 1;
  int stored = 0, head = 0;
  for (; summary.iterations < options.max_iterations; ++summary.iterations) {
    if (!std::isfinite(cost)) break;
    if (g.lpNorm<Eigen::Infinity>() <= options.gradient_tolerance * std::max(1.0, x.lpNorm<Eigen::Infinity>())) {
      summary.converged = true;
      break;
    }
    // Two-loop recursion: d = −H g.
    d = -g;
    for (int k = 0; k < stored; ++k) {
      const int i = (head - 1 - k + m) % m;
      alpha[i] = rho[i] * s[i].dot(d);
      d -= alpha[i] * y[i];
    }
    if (stored > 0) {
      const int last = (head - 1 + m) % m;
      d *= s[last].dot(y[last]) / y[last].squaredNorm();
    } else {
      d /= std::max(1.0, g.norm());
    }
    for (int k = stored - 1; k >= 0; --k) {
      const int i = (head - 1 - k + m) % m;
      const double beta = rho[i] * y[i].dot(d);
      d += (alpha[i] - beta) * s[i];
    }
    double gd = g.dot(d);
    if (gd >= 0) {  // not a descent direction: restart from steepest descent
      d = -g / std::max(1.0, g.norm());
      gd = g.dot(d);
      stored = 0;
    }
    // Weak Wolfe line search by bracketing and bisection (Lewis & Overton).
    double lo = 0.0, hi = std::numeric_limits<double>::infinity(), t = 1.0, cost_new = cost;
    bool accepted = false;
    for (int ls = 0; ls < options.max_line_search; ++ls) {
      x_new = x + t * d;
      cost_new = f(x_new, &g_new);
      ++summary.evaluations;
      if (!std::isfinite(cost_new) || cost_new > cost + options.armijo * t * gd) {
        hi = t;
      } else if (g_new.dot(d) < options.wolfe * gd) {
        lo = t;
      } else {
        accepted = true;
        break;
      }
      t = std::isinf(hi) ? 2.0 * t : 0.5 * (lo + hi);
    }
    if (!accepted) {
      if (lo == 0.0) break;  // no decrease found along d
      x_new = x + lo * d;
      cost_new = f(x_new, &g_new);
      ++summary.evaluations;
    }
    s[head] = x_new - x;
    y[head] = g_new - g;
    const double sy = s[head].dot(y[head]);
    if (sy > 1e-12 * y[head].squaredNorm()) {
      rho[head] = 1.0 / sy;
      head = (head + 1) % m;
      stored = std::min(stored + 1, m);
    }
    const double decrease = cost - cost_new;
    x.swap(x_new);
    g.swap(g_new);
    cost = cost_new;
    if (decrease <= options.cost_tolerance * std::max(1.0, std::abs(cost))) {
      summary.converged = true;
      ++summary.iterations;
      break;
    }
  }
  summary.final_cost = cost;
  return summary;
}

}  // namespace mavis
