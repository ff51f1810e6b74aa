// Equirectangular env-map geometry (see conventions.h): texel <-> direction,
// texel bounds and exact solid angles. Pure functions, thread-safe.
#pragma once

#include <Eigen/Core>

namespace umbra {

struct EnvGrid {
  int height = 32;  // rows, zenith to nadir
  int width = 64;   // columns, azimuth 0 .. 2pi from +X towards +Y

  int size() const { return height * width; }
  int Index(int row, int col) const { return row * width + col; }

  // Polar angle of the top (row) edge of a row, radians, in [0, pi].
  double ThetaEdge(int row) const;
  // Azimuth of the left edge of a column, radians, in [0, 2pi].
  double PhiEdge(int col) const;
  // Exact solid angle of texel (row, *), steradians.
  double SolidAngle(int row) const;
  // Unit direction at fractional texel coordinates: (row + a, col + b) with
  // a, b in [0, 1]; a, b are uniform in (cos theta, phi) so that uniform
  // (a, b) samples the texel uniformly in solid angle.
  Eigen::Vector3d DirectionUniform(int row, int col, double a, double b) const;
  // Centre direction of a texel (midpoint in theta and phi).
  Eigen::Vector3d CenterDirection(int row, int col) const;
  // Texel containing a direction (need not be normalised, must be non-zero).
  void TexelOf(const Eigen::Vector3d& dir, int* row, int* col) const;
};

// Direction -> (theta, phi) with phi in [0, 2pi).
void DirectionToAngles(const Eigen::Vector3d& dir, double* theta, double* phi);
Eigen::Vector3d AnglesToDirection(double theta, double phi);

}  // namespace umbra
