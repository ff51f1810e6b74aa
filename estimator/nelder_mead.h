// Derivative-free minimisation of a function of a few variables (the
// Nelder-Mead simplex method), used by the silhouette alignment
// (io/alignment.cc) where the cost is a ray-cast image comparison with no
// usable gradient. Pure compute; thread-compatible (the cost function is
// called from the calling thread only).
#pragma once

#include <functional>

#include <Eigen/Core>

namespace umbra {

struct NelderMeadMinimum {
  Eigen::VectorXd x;    // best point found
  double f = 0;         // cost at x
  int evaluations = 0;  // calls of the cost function, the initial simplex included
};

// Minimises `f` from `x0` (size >= 1) with an initial simplex x0 + step e_i
// (reflection 1, expansion 2, contraction 1/2, shrink 1/2), stopping when
// every vertex is within tol_x of the best one in every coordinate or once
// max_evaluations is reached (a shrink may finish its n evaluations past it).
// Aborts on an empty x0 (a programming error).
NelderMeadMinimum MinimizeNelderMead(const std::function<double(const Eigen::VectorXd&)>& f,
                                     const Eigen::VectorXd& x0, double step, double tol_x, int max_evaluations);

}  // namespace umbra
