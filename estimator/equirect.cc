#include "estimator/equirect.h"

#include <algorithm>
#include <cmath>

#include "estimator/conventions.h"

namespace umbra {

double EnvGrid::ThetaEdge(int row) const { return kPi * row / height; }

double EnvGrid::PhiEdge(int col) const { return 2.0 * kPi * col / width; }

double EnvGrid::SolidAngle(int row) const {
  return (2.0 * kPi / width) * (std::cos(ThetaEdge(row)) - std::cos(ThetaEdge(row + 1)));
}

Eigen::Vector3d EnvGrid::DirectionUniform(int row, int col, double a, double b) const {
  const double c0 = std::cos(ThetaEdge(row));
  const double c1 = std::cos(ThetaEdge(row + 1));
  // Uniform in cos(theta) is uniform in solid angle within the texel.
  const double cos_theta = c0 + (c1 - c0) * a;
  const double sin_theta = std::sqrt(std::max(0.0, 1.0 - cos_theta * cos_theta));
  const double phi = PhiEdge(col) + (2.0 * kPi / width) * b;
  return {sin_theta * std::cos(phi), sin_theta * std::sin(phi), cos_theta};
}

Eigen::Vector3d EnvGrid::CenterDirection(int row, int col) const {
  return AnglesToDirection(kPi * (row + 0.5) / height, 2.0 * kPi * (col + 0.5) / width);
}

void EnvGrid::TexelOf(const Eigen::Vector3d& dir, int* row, int* col) const {
  double theta, phi;
  DirectionToAngles(dir, &theta, &phi);
  *row = std::clamp(static_cast<int>(theta / kPi * height), 0, height - 1);
  *col = std::clamp(static_cast<int>(phi / (2.0 * kPi) * width), 0, width - 1);
}

void DirectionToAngles(const Eigen::Vector3d& dir, double* theta, double* phi) {
  // atan2 keeps full precision near the poles, where acos(z) does not.
  *theta = std::atan2(std::hypot(dir.x(), dir.y()), dir.z());
  double p = std::atan2(dir.y(), dir.x());
  if (p < 0) p += 2.0 * kPi;
  if (p >= 2.0 * kPi) p = 0.0;
  *phi = p;
}

Eigen::Vector3d AnglesToDirection(double theta, double phi) {
  return {std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta)};
}

}  // namespace umbra
