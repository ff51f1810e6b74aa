#include "estimator/environment.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "estimator/conventions.h"
#include "estimator/equirect.h"

namespace umbra {
namespace {

constexpr double kTwoPi = 2.0 * kPi;
// Within about 1e-9 rad of a pole the density ~ 1 / sin(theta) is treated as
// undefined: Sample and Pdf both report 0 there (never sampled in practice).
constexpr double kMinSinTheta = 1e-9;

// Rec. 709 luminance of linear RGB: the importance of a pixel.
double Luminance(const Eigen::Vector3f& c) { return umbra::Luminance<double>(c.x(), c.y(), c.z()); }

double WrapAngle(double phi) {
  phi = std::fmod(phi, kTwoPi);
  if (phi < 0) phi += kTwoPi;
  return phi >= kTwoPi ? 0.0 : phi;  // fmod of a tiny negative can round up to 2pi
}

// Index of the piece that `target` (in [cdf[0], cdf[n])) falls in, for an
// unnormalised prefix-sum array cdf[0..n] with cdf[0] = 0: the first k with
// cdf[k + 1] > target, so that piece k has a positive weight. `offset`
// receives the position of target inside the piece, in [0, 1).
int FindPiece(const double* cdf, int n, double target, double* offset) {
  int k = static_cast<int>(std::upper_bound(cdf + 1, cdf + n + 1, target) - (cdf + 1));
  if (k >= n) {
    // target rounded up to the total: take the last piece with weight.
    k = n - 1;
    while (k > 0 && !(cdf[k + 1] > cdf[k])) --k;
  }
  const double width = cdf[k + 1] - cdf[k];
  const double t = width > 0 ? (target - cdf[k]) / width : 0.5;
  *offset = std::clamp(t, 0.0, std::nextafter(1.0, 0.0));
  return k;
}

}  // namespace

EnvironmentLight::EnvironmentLight(int height, int width, int channels, const std::vector<float>& data,
                                   double rotation_deg, EnvLookup lookup)
    : height_(height), width_(width), rotation_deg_(rotation_deg), lookup_(lookup) {
  if (height < 1 || width < 1)
    throw std::invalid_argument("environment map must be at least 1 x 1 pixels, got " + std::to_string(height) +
                                " x " + std::to_string(width));
  if (channels != 1 && channels != 3)
    throw std::invalid_argument("environment map must have 1 or 3 channels, got " + std::to_string(channels));
  const size_t n = static_cast<size_t>(height) * width;
  if (data.size() != n * channels)
    throw std::invalid_argument("environment map data has " + std::to_string(data.size()) + " values, expected " +
                                std::to_string(n * channels) + " (" + std::to_string(height) + " x " +
                                std::to_string(width) + " x " + std::to_string(channels) + ")");
  if (!std::isfinite(rotation_deg)) throw std::invalid_argument("environment rotation must be finite");
  rotation_rad_ = WrapAngle(rotation_deg * kPi / 180.0);
  pixels_.resize(n);
  for (size_t i = 0; i < n; ++i) {
    for (int c = 0; c < 3; ++c) {
      const float v = data[i * channels + (channels == 3 ? c : 0)];
      if (!std::isfinite(v) || v < 0)
        throw std::invalid_argument("environment map pixel (" + std::to_string(i / width) + ", " +
                                    std::to_string(i % width) + ") has value " + std::to_string(v) +
                                    ": radiance must be finite and >= 0 (clamp the HDRI first)");
      pixels_[i][c] = v;
    }
  }
  // Sampling weights luminance * sin(theta at the row centre): the sin makes
  // the piecewise-constant density in (theta, phi) follow power per solid
  // angle (dw = sin theta dtheta dphi), so polar rows are not oversampled.
  row_cdf_.assign(height + 1, 0.0);
  col_cdf_.assign(static_cast<size_t>(height) * (width + 1), 0.0);
  for (int r = 0; r < height; ++r) {
    const double sin_theta = std::sin(kPi * (r + 0.5) / height);
    double* cdf = &col_cdf_[static_cast<size_t>(r) * (width + 1)];
    for (int c = 0; c < width; ++c) cdf[c + 1] = cdf[c] + Luminance(Pixel(r, c)) * sin_theta;
    row_cdf_[r + 1] = row_cdf_[r] + cdf[width];
  }
  total_weight_ = row_cdf_[height];
  if (!std::isfinite(total_weight_))
    throw std::invalid_argument("environment map's total luminance overflows");
}

EnvironmentLight EnvironmentLight::Constant(const Eigen::Vector3f& radiance) {
  // 64 x 128 pixels: fine enough that the piecewise density is close to
  // uniform in solid angle (next-event estimation then has little variance).
  const int h = 64, w = 128;
  std::vector<float> data(static_cast<size_t>(h) * w * 3);
  for (size_t i = 0; i < data.size(); ++i) data[i] = radiance[static_cast<int>(i % 3)];
  return EnvironmentLight(h, w, 3, data);
}

void EnvironmentLight::SourceAngles(const Eigen::Vector3d& dir, double* theta, double* phi) const {
  DirectionToAngles(dir, theta, phi);
  // Content at source phi appears at phi + rotation, so look up phi - rotation.
  *phi = WrapAngle(*phi - rotation_rad_);
}

Eigen::Vector3f EnvironmentLight::Radiance(const Eigen::Vector3d& dir) const {
  double theta, phi;
  SourceAngles(dir, &theta, &phi);
  const double fx = phi / kTwoPi * width_;   // continuous column, pixel x spans [x, x + 1)
  const double fy = theta / kPi * height_;   // continuous row
  if (lookup_ == EnvLookup::kNearest) {
    const int col = std::clamp(static_cast<int>(fx), 0, width_ - 1);
    const int row = std::clamp(static_cast<int>(fy), 0, height_ - 1);
    return Pixel(row, col);
  }
  // Bilinear between pixel centres (x + 0.5, y + 0.5).
  const double x = fx - 0.5, y = fy - 0.5;
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  const float tx = static_cast<float>(x - x0), ty = static_cast<float>(y - y0);
  const int xa = ((x0 % width_) + width_) % width_, xb = (xa + 1) % width_;  // wrap in phi
  const int ya = std::clamp(y0, 0, height_ - 1), yb = std::clamp(y0 + 1, 0, height_ - 1);  // clamp in theta
  return (1 - ty) * ((1 - tx) * Pixel(ya, xa) + tx * Pixel(ya, xb)) + ty * ((1 - tx) * Pixel(yb, xa) + tx * Pixel(yb, xb));
}

EnvSample EnvironmentLight::Sample(double u1, double u2) const {
  EnvSample s;
  u1 = std::clamp(u1, 0.0, 1.0);
  u2 = std::clamp(u2, 0.0, 1.0);
  if (uniform_fallback()) {
    // Uniform sphere: z uniform in [-1, 1], phi uniform; pdf = 1 / (4 pi).
    const double z = 1.0 - 2.0 * u1;
    const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
    const double phi = kTwoPi * u2;
    s.dir = Eigen::Vector3d(r * std::cos(phi), r * std::sin(phi), z);
    s.radiance = Radiance(s.dir);
    s.pdf = 1.0 / (4.0 * kPi);
    return s;
  }
  double dv, du;
  const int row = FindPiece(row_cdf_.data(), height_, u1 * total_weight_, &dv);
  const double* cdf = &col_cdf_[static_cast<size_t>(row) * (width_ + 1)];
  const int col = FindPiece(cdf, width_, u2 * cdf[width_], &du);
  const double theta = kPi * (row + dv) / height_;
  const double phi_source = kTwoPi * (col + du) / width_;
  const double sin_theta = std::sin(theta);
  s.dir = AnglesToDirection(theta, WrapAngle(phi_source + rotation_rad_));
  s.radiance = Radiance(s.dir);
  if (!(sin_theta > kMinSinTheta)) return s;  // at a pole: density undefined, pdf 0 = skip
  // p(pixel) = w / total; pdf(w) = p(pixel) H W / (2 pi^2 sin theta).
  const double p_pixel = (cdf[col + 1] - cdf[col]) / total_weight_;
  s.pdf = p_pixel * height_ * width_ / (2.0 * kPi * kPi * sin_theta);
  return s;
}

double EnvironmentLight::Pdf(const Eigen::Vector3d& dir) const {
  if (uniform_fallback()) return 1.0 / (4.0 * kPi);
  double theta, phi;
  SourceAngles(dir, &theta, &phi);
  const double sin_theta = std::sin(theta);
  if (!(sin_theta > kMinSinTheta)) return 0;
  const int row = std::clamp(static_cast<int>(theta / kPi * height_), 0, height_ - 1);
  const int col = std::clamp(static_cast<int>(phi / kTwoPi * width_), 0, width_ - 1);
  const double* cdf = &col_cdf_[static_cast<size_t>(row) * (width_ + 1)];
  const double p_pixel = (cdf[col + 1] - cdf[col]) / total_weight_;
  return p_pixel * height_ * width_ / (2.0 * kPi * kPi * sin_theta);
}

}  // namespace umbra
