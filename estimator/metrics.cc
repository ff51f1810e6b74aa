#include "estimator/metrics.h"

#include <algorithm>
#include <cmath>

#include "estimator/conventions.h"

namespace umbra {

double MaskedRmse(const Eigen::VectorXd& estimate, const Eigen::VectorXd& truth, const std::vector<std::uint8_t>& mask) {
  double sum = 0;
  long count = 0;
  for (Eigen::Index i = 0; i < truth.size(); ++i) {
    if (!mask.empty() && mask[i] == 0) continue;
    const double d = estimate[i] - truth[i];
    sum += d * d;
    ++count;
  }
  return count > 0 ? std::sqrt(sum / count) : 0.0;
}

double MaskedSsim(const EnvGrid& grid, const Eigen::VectorXd& x, const Eigen::VectorXd& y,
                  const std::vector<std::uint8_t>& mask) {
  auto kept = [&](int i) { return mask.empty() || mask[i] != 0; };
  double lo = INFINITY, hi = -INFINITY;
  for (int i = 0; i < grid.size(); ++i)
    if (kept(i)) {
      lo = std::min(lo, y[i]);
      hi = std::max(hi, y[i]);
    }
  if (!(hi >= lo)) return 0;
  const double range = std::max(hi - lo, 1e-300);
  const double c1 = std::pow(0.01 * range, 2), c2 = std::pow(0.03 * range, 2);
  constexpr int kRadius = 3;
  double weights[2 * kRadius + 1];
  for (int k = -kRadius; k <= kRadius; ++k) weights[k + kRadius] = std::exp(-0.5 * k * k / (1.5 * 1.5));
  double total = 0;
  int count = 0;
  for (int r = 0; r < grid.height; ++r)
    for (int c = 0; c < grid.width; ++c) {
      if (!kept(grid.Index(r, c))) continue;
      double w_sum = 0, mx = 0, my = 0, sxx = 0, syy = 0, sxy = 0;
      for (int dr = -kRadius; dr <= kRadius; ++dr) {
        const int rr = r + dr;
        if (rr < 0 || rr >= grid.height) continue;
        for (int dc = -kRadius; dc <= kRadius; ++dc) {
          const int cc = ((c + dc) % grid.width + grid.width) % grid.width;
          const int i = grid.Index(rr, cc);
          if (!kept(i)) continue;
          const double w = weights[dr + kRadius] * weights[dc + kRadius];
          w_sum += w;
          mx += w * x[i];
          my += w * y[i];
          sxx += w * x[i] * x[i];
          syy += w * y[i] * y[i];
          sxy += w * x[i] * y[i];
        }
      }
      mx /= w_sum;
      my /= w_sum;
      const double vx = std::max(0.0, sxx / w_sum - mx * mx), vy = std::max(0.0, syy / w_sum - my * my);
      const double cxy = sxy / w_sum - mx * my;
      total += ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2));
      ++count;
    }
  return count > 0 ? total / count : 0.0;
}

double AngleBetweenDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const double c = std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0);
  return std::acos(c) * 180.0 / kPi;
}

}  // namespace umbra
