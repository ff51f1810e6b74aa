// Every way umbra can solve the per-frame differential system of one model,
// behind one interface, so that the solver report (`umbra report`,
// docs/BENCHMARKS.md) can put their error against their run time. All of
// them solve, or approximate, the same problem as SolveDifferential
// (estimator/model.h):
//   dx = B^-1 A^T dy,   B = A^T A + lambda_s s D^T D + lambda_r s I.
//
// | kind                 | per frame                                            | exact? |
// |----------------------|------------------------------------------------------|--------|
// | kCholesky            | SolveDifferential: A^T dy (16-bit fixed-point A,     | yes    |
// |                      | float accumulation, for rcond >= kFixed16Rcond), two |        |
// |                      | triangular solves (double), backward-error check     |        |
// |                      | (the daemon's default)                               |        |
// | kCholeskyNoCheck     | the same without the backward-error check            | yes    |
// | kCholeskyFloat       | kCholesky with A^T dy in float32 products            | yes    |
// | kCholeskyDouble      | A^T dy accumulated in double, two triangular solves:  | yes    |
// |                      | the accurate reference (SolveDifferential's path for  |        |
// |                      | models with rcond < 1e-6)                             |        |
// | kDenseOperator       | dx = P dy, P = B^-1 A^T precomputed in double,       | 2^-15  |
// |                      | stored in 16-bit fixed point per texel (fixed16.h):  |        |
// |                      | one matrix-vector product                            |        |
// | kDenseFloat          | the same with P stored in float32                    | float  |
// | kLowRank             | dx = U_k (U_k^T P dy): the rank-k truncated SVD of P | no     |
// | kConjugateGradient   | Jacobi-preconditioned CG on B dx = A^T dy, warm-     | at cap |
// |                      | started from the previous frame's dx, fixed cap      |        |
// | kGradientDescent     | x <- x + (b - B x) / L from x = 0, L = lambda_max(B): | at cap |
// |                      | the paper's baseline (Table 1), fixed cap             |        |
// | kRefactor            | A^T A formed (double) and B factored anew every frame | yes    |
//
// The low-rank operator truncates the SVD of P = B^-1 A^T, not the
// eigendecomposition of B^-1: P P^T = B^-1 A^T A B^-1 (the noise covariance
// of dx for white dy) is eigendecomposed in double, U_k holds its k leading
// eigenvectors, and P_k = U_k U_k^T P is the best rank-k approximation of P
// in the 2- and Frobenius norms (Eckart-Young). For any dy,
// ||P dy - P_k dy|| is non-increasing in k (nested orthogonal projections).
//
// Accuracy: SolveDifferential forms A^T dy in fixed point or float (model.h
// ProductPrecision); the rounding (~1e-5 or ~1e-7 relative to
// sum |A||dy|) is amplified by up to the condition number of B, so on an
// ill-conditioned model it differs from the exact solve by far more than the
// rounding (float: about 1e-4 at condition 3e4), which is why the fixed-point
// copy is used only below condition 1e4. P dy has no such amplification.
// Comparisons against "the exact solution" therefore use kCholeskyDouble.
//
// Scope: one channel group at a time like SolveDifferential (frames of a
// one-channel transport may have any number of channels; an RGB transport
// needs 3-channel frames, channel c using system c). These solvers take no
// valid mask: frames with saturated or non-finite pixels are for
// SolveDifferential, which removes them exactly; here a non-finite dy is
// refused with kBadInput. Solve never throws; construction throws
// std::invalid_argument (bad options, naming the field) or NumericalError.
// A solver is not thread-safe (CG keeps its warm start); a SolverFactory
// and the model must outlive the solvers it makes.
#pragma once

#include <cstddef>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "estimator/model.h"

namespace umbra {

enum class SolverKind {
  kCholesky,
  kCholeskyNoCheck,
  kCholeskyDouble,
  kCholeskyFloat,
  kDenseOperator,
  kDenseFloat,
  kLowRank,
  kConjugateGradient,
  kGradientDescent,
  kRefactor,
};

// "cholesky", "cholesky_nocheck", "cholesky_double", "cholesky_f32", "dense", "dense_f32", "lowrank",
// "cg", "gd", "refactor".
const char* SolverKindName(SolverKind kind);
// The inverse of SolverKindName; false if `name` is none of them.
bool ParseSolverKind(const std::string& name, SolverKind* kind);

struct SolverOptions {
  SolverKind kind = SolverKind::kCholesky;
  int rank = 0;            // kLowRank: k, in [1, kept_texels]
  int max_iterations = 0;  // kConjugateGradient, kGradientDescent: the cap, >= 1
  bool warm_start = true;  // kConjugateGradient: start from the previous frame's dx (else from 0)
  // kConjugateGradient: also stop when ||B x - b|| <= tolerance ||b||
  // (0 = always run to the cap, as the report does to time the cap).
  double tolerance = 0;
  // Every violation (empty = fine); `model` bounds the rank.
  std::vector<std::string> Check(const Model& model) const;
  // A short unique label: "cholesky", "dense", "lowrank_k128", "cg_it10",
  // "cg_it10_cold", "gd_it100", "refactor".
  std::string Label() const;
};

// What one frame (one channel) costs, for comparing with the machine's
// limits: bytes that must come from memory and floating-point operations.
struct SolverCost {
  double bytes_per_frame = 0;  // matrices streamed per frame (vectors neglected)
  double flops_per_frame = 0;  // multiply-adds count as 2
  // Memory of what the solver streams or holds per channel: the operator
  // itself (P, the low-rank factors) or the model arrays it uses (A, L, B).
  std::size_t operator_bytes = 0;
  double setup_seconds = 0;    // precomputation (including shared parts, first time)
};

class DifferentialSolver {
 public:
  virtual ~DifferentialSolver() = default;
  const SolverOptions& options() const { return options_; }
  const SolverCost& cost() const { return cost_; }

  // One frame: dy [kept_pixels x C] -> dx [kept_texels x C] (double).
  // Returns kBadInput for a wrong shape or non-finite values, kNotFinite /
  // kSingular if the solve fails; dx is then zero.
  virtual SolveStatus Solve(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXd* dx) = 0;

  // K frames of a one-channel transport at once (offline replay):
  // dy [kept_pixels x K] -> dx [kept_texels x K] float. The operator
  // solvers use one matrix-matrix product; the default solves the columns
  // one by one in order (so CG's warm start follows the columns).
  virtual SolveStatus SolveBatch(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXf* dx);

  // Forgets any state carried between frames (CG's warm start).
  virtual void Reset() {}

 protected:
  friend class SolverFactory;  // fills cost_.setup_seconds
  DifferentialSolver(const Model& model, SolverOptions options) : model_(model), options_(std::move(options)) {}
  // Shape and finiteness of a frame; false with `status` set.
  bool CheckFrame(const Eigen::Ref<const Eigen::MatrixXf>& dy, SolveStatus* status) const;
  // The same for a batch (a one-channel transport, frames as columns); a
  // bad batch also gets dx zeroed.
  bool CheckBatch(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXf* dx, SolveStatus* status) const;
  // The system index of frame column c.
  int Group(int column) const { return model_.transport.channels == 1 ? 0 : column; }

  const Model& model_;
  SolverOptions options_;
  SolverCost cost_;
};

// Makes solvers of one model, sharing precomputations between them (the
// explicit B^-1 and P, P's SVD basis, lambda_max of B): one factory makes
// every rank of the low-rank operator from a single eigendecomposition.
class SolverFactory {
 public:
  explicit SolverFactory(const Model& model);
  ~SolverFactory();
  SolverFactory(const SolverFactory&) = delete;
  SolverFactory& operator=(const SolverFactory&) = delete;

  // Throws std::invalid_argument listing every violation of options.Check().
  std::unique_ptr<DifferentialSolver> Make(const SolverOptions& options);

  struct Shared;  // per channel system: B^-1, P^T, the SVD basis, lambda_max (lazily)

 private:
  const Model& model_;
  std::unique_ptr<Shared> shared_;
};

// The unconstrained solve clipped at 0 (the cheap alternative to
// EstimateNonNegative for absolute maps): x = max(0, B^-1 A^T y), with
// SolveDifferential's exact exclusion of invalid pixels.
SolveStatus EstimateClippedUnconstrained(const Model& model, const Eigen::Ref<const Eigen::MatrixXf>& y,
                                         const std::vector<std::uint8_t>& valid, Eigen::MatrixXd* x);

// ---------------------------------------------------------------------------
// Choosing lambda_s and lambda_r (the report's sweep): the L-curve (Hansen
// 1992: log residual norm against log regulariser norm) and generalised
// cross-validation (Golub, Heath & Wahba 1979):
//   GCV(lambda) = M ||A dx - dy||^2 / (M - trace(H))^2,   H = A B^-1 A^T,
// trace(H) = trace(B^-1 A^T A) (the effective number of parameters).

// A^T A of one channel, [N x N] double, recovered exactly as BuildChannelSystem formed it:
//   A^T A = B - lambda_s s D^T D - lambda_r s I.
Eigen::MatrixXd NormalMatrix(const Model& model, int system = 0);

struct LambdaPoint {
  double lambda_s = 0, lambda_r = 0;
  double residual_norm = 0;     // sqrt(sum over frames ||A dx - dy||^2)
  double solution_norm = 0;     // sqrt(sum over frames ||dx||^2)
  double smoothness_norm = 0;   // sqrt(sum over frames ||D dx||^2)
  double effective_parameters = 0;  // trace(H)
  double gcv = 0;               // M F ||r||^2 / (M F - F trace H)^2 over F frames (the frames pooled)
  double rcond = 0;             // of B at these lambdas
  bool ok = false;              // B factored
  Eigen::MatrixXd dx;           // [N x F] solutions (for errors against truth)
};

// Solves every frame (dy: [kept_pixels x F], one channel, system 0; A^T dy
// in double) at the given lambdas with a fresh factor of B(lambda) built from `ata` (from
// NormalMatrix) and `dtd` (SmoothnessGram of the kept texels). Never
// throws: a singular B gives ok = false.
LambdaPoint EvaluateLambdas(const Model& model, const Eigen::MatrixXd& ata, const Eigen::MatrixXd& dtd,
                            const Eigen::Ref<const Eigen::MatrixXf>& dy, double lambda_s, double lambda_r);

}  // namespace umbra
