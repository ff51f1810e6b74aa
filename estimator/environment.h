// The distant environment as a light source for the Monte Carlo renderer
// (estimator/path_tracer.h): a full-resolution equirectangular RGB radiance
// map looked up continuously, and importance sampling of it.
//
// Mapping (conventions.h): source pixel (row y, column x) of an H x W map has
// its centre at theta = pi (y + 0.5) / H (row 0 = zenith, +Z) and
// phi = 2 pi (x + 0.5) / W, phi from +X towards +Y. An optional rotation about
// +Z moves the content at phi to phi + rotation (as io's ResampleEquirect).
//
// Sampling: a piecewise-constant 2D distribution over source pixels with
// weights luminance(pixel) * sin(theta_centre) (marginal over rows,
// conditional over columns, from prefix sums), the direction uniform in
// (theta, phi) inside the chosen pixel. Its density in solid angle is
//   pdf(w) = p(pixel) / (dtheta dphi sin theta) = p(pixel) H W / (2 pi^2 sin theta)
// (dw = sin theta dtheta dphi). Pdf() is that same density, so Sample and Pdf
// agree everywhere; within about 1e-9 rad of a pole (sin theta -> 0) both
// report 0, so no caller ever divides by a vanishing density. A map whose
// luminance is zero everywhere falls back to uniform sphere sampling,
// pdf = 1 / (4 pi).
//
// Thread-safety: immutable after construction; every method is const and may
// be called from any number of threads.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace umbra {

// How Radiance() reads between pixel centres.
enum class EnvLookup {
  kBilinear,  // bilinear, wrapping in phi, clamped in theta (the default)
  kNearest,   // piecewise constant: the pixel containing the direction
};

struct EnvSample {
  Eigen::Vector3d dir = Eigen::Vector3d::UnitZ();  // unit direction in world
  Eigen::Vector3f radiance = Eigen::Vector3f::Zero();  // Radiance(dir), linear RGB
  double pdf = 0;  // density in solid angle, 1/sr; 0 = unusable sample (skip it)
};

class EnvironmentLight {
 public:
  // `data`: [height x width x channels] row-major, channels interleaved (the
  // layout of io's EnvImage), channels 1 (grey, replicated) or 3 (linear RGB).
  // Values must be finite and >= 0 (callers clamp decoded HDRIs first).
  // Throws std::invalid_argument on a bad size, channel count, value or
  // non-finite rotation, naming the problem.
  EnvironmentLight(int height, int width, int channels, const std::vector<float>& data, double rotation_deg = 0.0,
                   EnvLookup lookup = EnvLookup::kBilinear);

  // A uniform environment (radiance the same in every direction).
  static EnvironmentLight Constant(const Eigen::Vector3f& radiance);

  // Radiance arriving from direction `dir` (need not be normalised; non-zero).
  Eigen::Vector3f Radiance(const Eigen::Vector3d& dir) const;
  // Draws a direction from (u1, u2) in [0, 1)^2.
  EnvSample Sample(double u1, double u2) const;
  // The solid-angle density Sample() draws `dir` with (0 where it never does).
  double Pdf(const Eigen::Vector3d& dir) const;

  int height() const { return height_; }
  int width() const { return width_; }
  double rotation_deg() const { return rotation_deg_; }
  // True when the map is black and sampling is uniform over the sphere.
  bool uniform_fallback() const { return total_weight_ <= 0; }
  // Source pixel value (row, col), linear RGB, unrotated.
  const Eigen::Vector3f& Pixel(int row, int col) const { return pixels_[static_cast<size_t>(row) * width_ + col]; }

 private:
  // Direction -> (theta, phi in the unrotated source frame, in [0, 2pi)).
  void SourceAngles(const Eigen::Vector3d& dir, double* theta, double* phi) const;

  int height_ = 0;
  int width_ = 0;
  double rotation_deg_ = 0;
  double rotation_rad_ = 0;
  EnvLookup lookup_ = EnvLookup::kBilinear;
  std::vector<Eigen::Vector3f> pixels_;  // [height * width], row-major
  // Unnormalised prefix sums of the sampling weights:
  // row_cdf_[r + 1] = sum of the weights of rows 0..r (row_cdf_[0] = 0);
  // col_cdf_[r * (width + 1) + c + 1] = sum of the weights of row r, columns 0..c.
  std::vector<double> row_cdf_;
  std::vector<double> col_cdf_;
  double total_weight_ = 0;
};

}  // namespace umbra
