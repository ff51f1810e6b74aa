#include "estimator/robust.h"

#include <cmath>
#include <cstdio>

namespace umbra {
namespace {

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

}  // namespace

std::vector<std::string> RobustOptions::Check() const {
  std::vector<std::string> errors;
  if (!(huber_k > 0) || !std::isfinite(huber_k)) errors.push_back("huber_k must be finite and > 0, got " + Num(huber_k));
  if (!(student_nu > 0) || !std::isfinite(student_nu))
    errors.push_back("student_nu must be finite and > 0, got " + Num(student_nu));
  if (max_iterations < 1) errors.push_back("max_iterations must be >= 1, got " + std::to_string(max_iterations));
  if (!(tolerance >= 0)) errors.push_back("tolerance must be >= 0, got " + Num(tolerance));
  return errors;
}

double RobustWeight(double r, const RobustOptions& options) {
  if (!std::isfinite(r)) return 0.0;
  const double a = std::abs(r);
  if (options.loss == RobustLoss::kHuber) return a <= options.huber_k ? 1.0 : options.huber_k / a;
  return (options.student_nu + 1.0) / (options.student_nu + r * r);
}

RobustReport RobustSolve(const Eigen::VectorXd& dy, const Eigen::VectorXd& pixel_variance, const PixelSolve& solve,
                         const ForwardModel& forward, const RobustOptions& options, Eigen::VectorXd* dx,
                         Eigen::VectorXd* weights) {
  RobustReport report;
  const Eigen::Index m = dy.size();
  // Non-finite dy must not reach the solve even once: start from dy with those pixels zeroed.
  Eigen::VectorXd clean = dy;
  for (Eigen::Index i = 0; i < m; ++i)
    if (!std::isfinite(clean[i])) clean[i] = 0;
  *dx = solve(clean);
  if (weights) *weights = Eigen::VectorXd::Ones(m);
  if (pixel_variance.size() != m || !options.Check().empty()) return report;

  Eigen::VectorXd sigma(m), w = Eigen::VectorXd::Ones(m), previous = clean;
  for (Eigen::Index i = 0; i < m; ++i) {
    const double v = pixel_variance[i];
    sigma[i] = v > 0 && std::isfinite(v) ? std::sqrt(v) : 0.0;  // 0: cannot be judged
  }
  for (int pass = 0; pass < options.max_iterations; ++pass) {
    const Eigen::VectorXd y_hat = forward(*dx);
    if (y_hat.size() != m) break;
    Eigen::VectorXd pseudo(m);
    double moved2 = 0;
    int down = 0;
    for (Eigen::Index i = 0; i < m; ++i) {
      if (!std::isfinite(dy[i])) {
        w[i] = 0;
      } else {
        w[i] = sigma[i] > 0 ? RobustWeight((dy[i] - y_hat[i]) / sigma[i], options) : 1.0;
      }
      // Student-t weights exceed 1 near r = 0; capped so a pseudo-observation never overshoots dy.
      w[i] = std::min(w[i], 1.0);
      if (w[i] < 1) ++down;
      pseudo[i] = std::isfinite(dy[i]) ? y_hat[i] + w[i] * (dy[i] - y_hat[i]) : y_hat[i];
      if (sigma[i] > 0) {
        const double move = (pseudo[i] - previous[i]) / sigma[i];
        moved2 += move * move;
      }
    }
    *dx = solve(pseudo);
    previous = pseudo;
    report.iterations = pass + 1;
    report.downweighted_pixels = down;
    report.last_change = m > 0 ? std::sqrt(moved2 / static_cast<double>(m)) : 0.0;
    if (report.last_change < options.tolerance) {
      report.converged = true;
      break;
    }
  }
  if (weights) *weights = w;
  return report;
}

}  // namespace umbra
