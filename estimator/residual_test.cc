#include "estimator/residual_test.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "estimator/detector.h"

namespace umbra {
namespace {

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

// Connected components (8-neighbour) of `marked` on a width x height image;
// per component its region statistics from `chi2_image`.
std::vector<ResidualRegion> Components(const std::vector<std::uint8_t>& marked, const std::vector<double>& chi2_image,
                                       int width, int height, int min_pixels) {
  std::vector<int> label(marked.size(), -1), stack;
  std::vector<ResidualRegion> regions;
  for (int start = 0; start < width * height; ++start) {
    if (!marked[start] || label[start] >= 0) continue;
    ResidualRegion region;
    region.u_min = region.u_max = start % width;
    region.v_min = region.v_max = start / width;
    double su = 0, sv = 0;
    label[start] = static_cast<int>(regions.size());
    stack.assign(1, start);
    while (!stack.empty()) {
      const int p = stack.back();
      stack.pop_back();
      const int u = p % width, v = p / width;
      ++region.pixels;
      region.chi2 += chi2_image[p];
      su += chi2_image[p] * u;
      sv += chi2_image[p] * v;
      region.u_min = std::min(region.u_min, u);
      region.u_max = std::max(region.u_max, u);
      region.v_min = std::min(region.v_min, v);
      region.v_max = std::max(region.v_max, v);
      for (int dv = -1; dv <= 1; ++dv)
        for (int du = -1; du <= 1; ++du) {
          const int nu = u + du, nv = v + dv;
          if (nu < 0 || nv < 0 || nu >= width || nv >= height) continue;
          const int q = nv * width + nu;
          if (marked[q] && label[q] < 0) {
            label[q] = label[start];
            stack.push_back(q);
          }
        }
    }
    region.centroid_u = region.chi2 > 0 ? su / region.chi2 : 0.5 * (region.u_min + region.u_max);
    region.centroid_v = region.chi2 > 0 ? sv / region.chi2 : 0.5 * (region.v_min + region.v_max);
    regions.push_back(region);  // kept for its label even if small; filtered below
  }
  std::vector<ResidualRegion> out;
  for (const ResidualRegion& r : regions)
    if (r.pixels >= min_pixels) out.push_back(r);
  return out;
}

}  // namespace

std::vector<std::string> ResidualTestOptions::Check() const {
  std::vector<std::string> errors;
  if (!(false_alarm > 0 && false_alarm < 1)) errors.push_back("false_alarm must be in (0, 1), got " + Num(false_alarm));
  if (!(kurtosis >= 1) || !std::isfinite(kurtosis)) errors.push_back("kurtosis must be finite and >= 1, got " + Num(kurtosis));
  if (!(region_level > 0) || !std::isfinite(region_level))
    errors.push_back("region_level must be finite and > 0, got " + Num(region_level));
  if (min_region_pixels < 1) errors.push_back("min_region_pixels must be >= 1, got " + std::to_string(min_region_pixels));
  if (max_regions < 0) errors.push_back("max_regions must be >= 0, got " + std::to_string(max_regions));
  return errors;
}

ResidualDof ResidualDegreesOfFreedom(const Eigen::MatrixXf& A, const Factor& factor) {
  const Eigen::Index m = A.rows(), n = A.cols();
  if (factor.L.rows() != n)
    throw std::invalid_argument("ResidualDegreesOfFreedom: A has " + std::to_string(n) + " columns but the factor is " +
                                std::to_string(factor.L.rows()) + " x " + std::to_string(factor.L.rows()));
  // A^T A in double, a block of rows at a time (a full double copy of A would be 8 M N bytes).
  Eigen::MatrixXd s = Eigen::MatrixXd::Zero(n, n);
  constexpr Eigen::Index kBlock = 2048;
  for (Eigen::Index r = 0; r < m; r += kBlock) {
    const Eigen::Index rows = std::min(kBlock, m - r);
    const Eigen::MatrixXd block = A.middleRows(r, rows).cast<double>();
    s.selfadjointView<Eigen::Lower>().rankUpdate(block.transpose());
  }
  s.triangularView<Eigen::StrictlyUpper>() = s.transpose();
  factor.SolveInPlace(&s);  // S = B^-1 A^T A
  const double trace = s.trace();
  const double trace_sq = (s.array() * s.transpose().array()).sum();
  ResidualDof dof;
  dof.effective_dof = 2 * trace - trace_sq;
  dof.expected_chi2 = static_cast<double>(m) - dof.effective_dof;
  return dof;
}

// 3x3 box of the normalised squared residual, then components.
ResidualResult TestResidual(const Eigen::VectorXd& dy, const Eigen::VectorXd& y_hat,
                            const Eigen::VectorXd& pixel_variance, double expected_chi2,
                            const std::vector<int>& kept_pixels, int image_width, int image_height,
                            const ResidualTestOptions& options) {
  ResidualResult result;
  const auto m = static_cast<Eigen::Index>(kept_pixels.size());
  if (dy.size() != m || y_hat.size() != m || pixel_variance.size() != m || image_width < 1 || image_height < 1 ||
      !options.Check().empty() || !(expected_chi2 > 0) || !std::isfinite(expected_chi2))
    return result;
  const int width = image_width, height = image_height, size = width * height;
  std::vector<double> chi2_image(static_cast<size_t>(size), 0.0);
  std::vector<std::uint8_t> used(static_cast<size_t>(size), 0);
  for (Eigen::Index i = 0; i < m; ++i) {
    const int p = kept_pixels[static_cast<size_t>(i)];
    const double r = dy[i] - y_hat[i], v = pixel_variance[i];
    if (p < 0 || p >= size || !std::isfinite(r) || !(v > 0) || !std::isfinite(v)) continue;
    chi2_image[static_cast<size_t>(p)] = r * r / v;
    used[static_cast<size_t>(p)] = 1;
    result.chi2 += r * r / v;
    ++result.pixels_used;
  }
  if (result.pixels_used == 0) return result;
  const double nu = expected_chi2 * result.pixels_used / static_cast<double>(m);
  const double z = DetectionThreshold(1, 2 * options.false_alarm);  // one-sided normal quantile
  const double h = 2.0 / (9.0 * nu);
  const double q = nu * std::pow(std::max(0.0, 1.0 - h + z * std::sqrt(h)), 3);
  const double threshold = nu + (q - nu) * std::sqrt((options.kurtosis - 1.0) / 2.0);
  result.expected_chi2 = nu;
  result.ratio = result.chi2 / nu;
  result.threshold_ratio = threshold / nu;
  result.score = (result.chi2 - nu) / std::sqrt(nu * std::max(options.kurtosis - 1.0, 1e-12));
  result.unexplained = result.chi2 > threshold;

  std::vector<std::uint8_t> marked(static_cast<size_t>(size), 0);
  for (int v = 0; v < height; ++v)
    for (int u = 0; u < width; ++u) {
      double sum = 0;
      int count = 0;
      for (int dv = -1; dv <= 1; ++dv)
        for (int du = -1; du <= 1; ++du) {
          const int nu_ = u + du, nv = v + dv;
          if (nu_ < 0 || nv < 0 || nu_ >= width || nv >= height) continue;
          const auto q_index = static_cast<size_t>(nv * width + nu_);
          if (!used[q_index]) continue;
          sum += chi2_image[q_index];
          ++count;
        }
      // Only used pixels are marked, so a region never spans pixels the model does not see.
      const auto index = static_cast<size_t>(v * width + u);
      marked[index] = used[index] && count > 0 && sum / count >= options.region_level;
    }
  result.regions = Components(marked, chi2_image, width, height, options.min_region_pixels);
  std::sort(result.regions.begin(), result.regions.end(),
            [](const ResidualRegion& a, const ResidualRegion& b) { return a.chi2 > b.chi2; });
  if (result.regions.size() > static_cast<size_t>(options.max_regions))
    result.regions.resize(static_cast<size_t>(options.max_regions));
  return result;
}

}  // namespace umbra
