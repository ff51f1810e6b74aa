// Robust differential solves for heavy-tailed pixel noise: iteratively
// reweighted least squares that keeps the model's one factor. Each iteration
// replaces dy by pseudo-observations dy_c = A dx + w (dy - A dx) (Huber 1981,
// sec. 7.8: the "modified residuals" form of IRLS), w_i the weight of pixel i
// given its normalised residual r_i / sigma_i, and solves again with the
// unweighted model: a fixed point of this map is the M-estimate, and no
// per-frame refactor is needed. A pixel far outside the noise (hot pixel,
// firefly, specular glint) is pulled back to within a few sigma of the model's
// prediction before it reaches the map.
//
// Pure: the solve and the forward model are callables, so this works with any
// solver (SolveDifferential, a cached factor, a test's dense matrix).
// Thread-safety: the functions hold no state; they are as thread-safe as the
// callables passed in. They do not throw unless the callables do.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace umbra {

enum class RobustLoss {
  kHuber,     // w = 1 for |r| <= k, k / |r| above (psi clipped at +-k sigma)
  kStudentT,  // w = (nu + 1) / (nu + r^2): redescending, for tails like a Student-t with nu degrees of freedom
};

struct RobustOptions {
  RobustLoss loss = RobustLoss::kHuber;
  double huber_k = 3;         // normalised residual where Huber weights start to fall, > 0
  double student_nu = 4;      // Student-t degrees of freedom, > 0
  int max_iterations = 3;     // reweighting passes after the plain solve, >= 1 (each: one forward product and one solve)
  double tolerance = 1e-3;    // stop early when the pseudo-observations move by less than this RMS, in units of sigma, >= 0
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

// dx = G dy for one channel's pixels [kept_pixels] -> texels [kept_texels].
using PixelSolve = std::function<Eigen::VectorXd(const Eigen::VectorXd& dy)>;
// y_hat = A dx, texels -> pixels.
using ForwardModel = std::function<Eigen::VectorXd(const Eigen::VectorXd& dx)>;

// Weight of a pixel with normalised residual r (r = residual / sigma), in
// (0, 1] for Huber, (0, (nu + 1) / nu] for Student-t. Non-finite r: 0.
double RobustWeight(double r, const RobustOptions& options);

struct RobustReport {
  int iterations = 0;          // reweighting passes done (0 when options are bad: dx is the plain solve)
  bool converged = false;      // the last pass moved the pseudo-observations by less than tolerance
  int downweighted_pixels = 0; // pixels with weight < 1 in the last pass
  double last_change = 0;      // RMS move of the last pass, units of sigma
};

// The robust solve. dy, pixel_variance: [kept_pixels]. A pixel whose dy is
// not finite gets weight 0 (its pseudo-observation is the model's
// prediction); one whose variance is not positive and finite cannot be
// judged and keeps weight 1. Weights are capped at 1 (a Student-t weight
// above 1 near r = 0 would push the pseudo-observation past dy). dx receives [kept_texels]; weights (optional)
// the last pass's per-pixel weights. Sizes that disagree: dx = solve(dy),
// iterations = 0.
RobustReport RobustSolve(const Eigen::VectorXd& dy, const Eigen::VectorXd& pixel_variance, const PixelSolve& solve,
                         const ForwardModel& forward, const RobustOptions& options, Eigen::VectorXd* dx,
                         Eigen::VectorXd* weights = nullptr);

}  // namespace umbra
