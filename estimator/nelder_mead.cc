#include "estimator/nelder_mead.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <vector>

namespace umbra {

NelderMeadMinimum MinimizeNelderMead(const std::function<double(const Eigen::VectorXd&)>& f,
                                     const Eigen::VectorXd& x0, double step, double tol_x, int max_evaluations) {
  if (x0.size() == 0) {
    std::fprintf(stderr, "MinimizeNelderMead: empty starting point\n");
    std::abort();
  }
  const int n = static_cast<int>(x0.size());
  std::vector<Eigen::VectorXd> xs(n + 1, x0);
  std::vector<double> fs(n + 1);
  NelderMeadMinimum m;
  for (int i = 0; i < n; ++i) xs[i + 1][i] += step;
  for (int i = 0; i <= n; ++i) fs[i] = f(xs[i]);
  m.evaluations = n + 1;
  std::vector<int> order(n + 1);
  while (m.evaluations < max_evaluations) {
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return fs[a] < fs[b]; });
    const int best = order[0], worst = order[n], second = order[n - 1];
    double size = 0;
    for (int i = 0; i <= n; ++i) size = std::max(size, (xs[i] - xs[best]).cwiseAbs().maxCoeff());
    if (size < tol_x) break;
    Eigen::VectorXd centroid = Eigen::VectorXd::Zero(n);
    for (int i = 0; i <= n; ++i)
      if (i != worst) centroid += xs[i];
    centroid /= n;
    const Eigen::VectorXd xr = centroid + (centroid - xs[worst]);
    const double fr = f(xr);
    ++m.evaluations;
    if (fr < fs[best]) {
      const Eigen::VectorXd xe = centroid + 2 * (centroid - xs[worst]);
      const double fe = f(xe);
      ++m.evaluations;
      if (fe < fr) {
        xs[worst] = xe, fs[worst] = fe;
      } else {
        xs[worst] = xr, fs[worst] = fr;
      }
    } else if (fr < fs[second]) {
      xs[worst] = xr, fs[worst] = fr;
    } else {
      const bool outside = fr < fs[worst];
      const Eigen::VectorXd xc = outside ? Eigen::VectorXd(centroid + 0.5 * (xr - centroid))
                                         : Eigen::VectorXd(centroid + 0.5 * (xs[worst] - centroid));
      const double fc = f(xc);
      ++m.evaluations;
      if (fc < (outside ? fr : fs[worst])) {
        xs[worst] = xc, fs[worst] = fc;
      } else {
        for (int i = 0; i <= n; ++i)
          if (i != best) {
            xs[i] = xs[best] + 0.5 * (xs[i] - xs[best]);
            fs[i] = f(xs[i]);
            ++m.evaluations;
          }
      }
    }
  }
  const int best = static_cast<int>(std::min_element(fs.begin(), fs.end()) - fs.begin());
  m.x = xs[best];
  m.f = fs[best];
  return m;
}

}  // namespace umbra
