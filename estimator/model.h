// The regularised model and its solves (docs/MODEL.md):
//   B = A^T W A + lambda_s s D^T D + lambda_r s I,   s = mean(diag(A^T W A)),
// factored once in double. W is the identity, or 0/1 per pixel when a frame's
// bad pixels are excluded. Per frame, the differential solve is
//   dx = B^-1 A^T W (y - y_ref)
// (one product with A^T and two triangular solves). Setup failures throw
// NumericalError; per-frame functions return a SolveStatus and never throw or
// produce NaN/Inf.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/fixed16.h"
#include "estimator/scene.h"
#include "estimator/transport.h"

namespace umbra {

class NumericalError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class FactorKind : std::uint32_t { kLlt = 1, kLdlt = 2 };

// A Cholesky (B = L L^T) or pivoted LDL^T (B = P^T L D L^T P) factor of an
// SPD matrix, stored explicitly so that it can be saved and reloaded.
struct Factor {
  FactorKind kind = FactorKind::kLlt;
  Eigen::MatrixXd L;              // [N x N] lower triangle used (unit diagonal for LDLT)
  Eigen::VectorXd d;              // LDLT only: D's diagonal
  Eigen::VectorXi transpositions; // LDLT only: Eigen's transpositions P
  double rcond = 0;               // reciprocal 1-norm condition estimate of B
  // rhs <- B^-1 rhs, in place, any number of columns.
  void SolveInPlace(Eigen::MatrixXd* rhs) const;
};

// Factors B: LLT first; if that fails, an explicit, logged LDLT fallback; if
// B is numerically singular (non-positive pivot or rcond below 1e-15 - no
// digit of the solution would be meaningful) throws NumericalError saying
// what to change. `what` names the system in messages; `note` (optional)
// receives one line describing what was done.
Factor FactorSpd(const Eigen::MatrixXd& B, const std::string& what, std::string* note = nullptr);

struct ChannelSystem {
  double scale = 0;   // s = mean(diag(A^T A)) for this channel
  Eigen::MatrixXd B;  // [kept_texels x kept_texels], double
  Factor factor;
  double b_norm = 0;  // ||B||_F, for backward errors (derived from B, not stored in files)
};

struct Model {
  Transport transport;
  Regularization regularization;
  InputOptions input;
  CameraModel camera;  // native resolution, with distortion (frames are undistorted in io/)
  std::string scene_hash;
  std::string scene_source;
  std::vector<ChannelSystem> systems;  // one per transport channel
  std::string factor_note;             // e.g. "LLT, rcond 3.1e-07"
  int transport_version = kTransportVersion;  // the builder that made A
  // The model file's checksum when it was loaded or saved (0 = not from a
  // file): what caches derived from the model are keyed by.
  std::uint64_t content_hash = 0;
  // transport.A per channel in 16-bit fixed point (estimator/fixed16.h),
  // derived on build and load, not stored in files: the per-frame product
  // A^T dy of well-conditioned models. Empty = the float32 path is used.
  std::vector<Fixed16Matrix> compact_a;
  // True once ReleaseFloatTransport freed transport.A's float copies: each
  // transport.A[c] is then 0 x 0 and compact_a is the transport.
  bool float_transport_released = false;

  int kept_pixels() const { return static_cast<int>(transport.kept_pixels.size()); }
  int kept_texels() const { return static_cast<int>(transport.kept_texels.size()); }
  // Largest estimated condition number over channels (1 / rcond).
  double ConditionEstimate() const;
  // (Re)makes compact_a from transport.A.
  void DeriveCompactTransport();
};

// Frees the float transport.A (half of a monitoring process's memory for the
// demo model: 71 MB) where every per-frame product can use compact_a, the
// 16-bit copy the solve already forms A^T dy from: every channel's copy is
// faithful (relative error <= kFixed16MaxRelativeError) and every system is
// conditioned for it (rcond >= kFixed16Rcond), so ResolvePrecision's choice
// and hence the solve are unchanged. Afterwards A x (TransportTimes) and the
// rows of excluded pixels (TransportRows) come from compact_a; whatever needs
// the float entries themselves (forming B, the noise propagation, the
// near-field model, the albedo refresh) must run before. Returns "" when
// released, else why not (nothing changed).
std::string ReleaseFloatTransport(Model* model);
// Rows `rows` of system `system`'s transport in double [rows.size() x N]:
// from the float A, or decoded from compact_a once it is released.
Eigen::MatrixXd TransportRows(const Model& model, int system, const std::vector<int>& rows);
// A x for the columns of x [N x C] with system `system`'s transport: the
// float A, or compact_a once released (within one step of each column's
// largest entry per term: about 1e-5 relative on the demo model).
Eigen::MatrixXf TransportTimes(const Model& model, int system, const Eigen::Ref<const Eigen::MatrixXf>& x);

// Forms and factors B for a transport. Throws NumericalError (singular) or
// std::invalid_argument (bad regularisation).
Model BuildModel(Transport transport, const Scene& scene);
// The same model at other lambdas without another pass over A: each stored
// B moves by (lambda_s' - lambda_s) s D^T D + (lambda_r' - lambda_r) s I
// (s unchanged; exact to rounding of B's entries) and is factored anew
// (N^3 / 3 flops: about 0.1 s at N = 1088, against seconds to form A^T A).
// Throws std::invalid_argument (bad lambdas) or NumericalError like
// BuildModel.
Model WithRegularization(Model model, const Regularization& reg);
// The system for one channel at given lambdas (used by BuildModel and tests).
ChannelSystem BuildChannelSystem(const Eigen::MatrixXf& A, const EnvGrid& grid, const std::vector<int>& kept_texels,
                                 const Regularization& reg, const std::string& what);

enum class SolveCode { kOk, kBadInput, kNotFinite, kNoValidPixels, kSingular };

// How a solve removed the frame's bad pixels.
enum class Exclusion {
  kNone,      // no pixel excluded
  kWoodbury,  // exact: low-rank update of the prefactored B
  kRefactor,  // exact: B - A_bad^T A_bad factored anew
  kZeroRhs,   // approximate: their right-hand side zeroed, B unchanged
};
const char* ExclusionName(Exclusion e);

// How SolveDifferential forms A^T dy. The rounding of this product is
// amplified by up to the condition number of B (docs/STABILITY.md), so kAuto
// picks the cheapest that stays accurate for the model:
//   rcond >= kFixed16Rcond and a faithful copy: kFixed16 (model.compact_a; half the bytes of float)
//   rcond >= kDoubleAccumulationRcond: kFloat32
//   below: kFloat64 (A converted to double a block at a time).
enum class ProductPrecision { kAuto, kFixed16, kFloat32, kFloat64 };
// With error diffusion (fixed16.h) the fixed-point A^T dy is about as
// accurate as float32 products on frames with a change: on the demo model at
// condition 1.4e4 the solve deviates from the exact one by 3e-5 (float32:
// 2e-5). On frames of pure noise, whose exact solution is itself only noise,
// the relative deviation grows with the condition number: 7e-5 there and
// 5e-4 on a random Lambertian transport at condition 2.5e4 (float32: 2e-6).
// The limit (condition 2e4) keeps every frame within the 1e-3 the report
// asks of an exact solver (docs/BENCHMARKS.md).
constexpr double kFixed16Rcond = 5e-5;
// And only while the copy is faithful as a whole: ||A - decoded||_F below
// this fraction of ||A||_F (Fixed16Matrix::relative_error; 2e-5 on the demo
// and the report's scenes, whose columns hold entries of similar size). A
// transport in which a few pixels dwarf the rest of a column would leave
// those few bits; it gets float32 products instead.
constexpr double kFixed16MaxRelativeError = 1e-4;
// Below this reciprocal condition number the float32 rounding of A^T y
// (~1e-7 relative) would dominate the solution error, so A^T y is
// accumulated in double.
constexpr double kDoubleAccumulationRcond = 1e-6;
// The precision kAuto resolves to for a model's channel system. Once the
// float transport is released (ReleaseFloatTransport) every request
// resolves to kFixed16, the only copy left.
ProductPrecision ResolvePrecision(const Model& model, int system, ProductPrecision requested);
// A^T y for the columns of y [kept_pixels x C] with system `system`'s
// transport, at the precision ResolvePrecision picks for `requested`. Every
// per-frame solver forms its right-hand side with it (after zeroing
// excluded pixels), so they all start from the same one.
Eigen::MatrixXd TransposeProduct(const Model& model, int system, const Eigen::Ref<const Eigen::MatrixXf>& y,
                                 ProductPrecision requested = ProductPrecision::kAuto);
// The bytes of the copy of A that TransposeProduct streams (the float32 one
// also for kFloat64, which converts it on the fly).
double TransposeProductBytes(const Model& model, int system, ProductPrecision requested = ProductPrecision::kAuto);

struct SolveOptions {
  // Up to this many excluded pixels are removed exactly by the Woodbury
  // identity on the prefactored B (cost about 2 N^2 k + k^3/3 for k pixels,
  // against N^3/3 for a refactor).
  int max_woodbury_rank = 1024;
  // Above that: true = refactor exactly; false = zero their right-hand side
  // only (fast, but B still counts their rows).
  bool refactor_above_rank = true;
  // Measure the normwise backward error ||B dx - z|| / (||B|| ||dx|| + ||z||)
  // (one extra product with B, about 20% of a solve) and, where it exceeds
  // refine_above, apply one step of iterative refinement.
  bool check_backward_error = true;
  double refine_above = 1e-12;
  ProductPrecision product = ProductPrecision::kAuto;
};

struct SolveStatus {
  SolveCode code = SolveCode::kOk;
  std::string message;  // empty when ok
  int excluded_pixels = 0;
  Exclusion exclusion = Exclusion::kNone;
  double backward_error = 0;  // after refinement, worst channel (0 if not checked)
  bool refined = false;       // one step of iterative refinement was applied
  bool ok() const { return code == SolveCode::kOk; }
};

// Differential solve. dy: [kept_pixels x C] (C = frame channels; with one
// transport channel all frame channels share its factor, else C must equal 3).
// valid: per kept pixel, 0 = exclude (saturated or invalid), or empty; rows
// with a non-finite value are excluded too. Excluded pixels are removed
// exactly (per SolveOptions), keeping the full model's regularisation:
// the result is the solve of (B - A_bad^T A_bad) dx = A_good^T dy_good.
// dx: [kept_texels x C].
SolveStatus SolveDifferential(const Model& model, const Eigen::Ref<const Eigen::MatrixXf>& dy,
                              const std::vector<std::uint8_t>& valid, Eigen::MatrixXd* dx,
                              const SolveOptions& options = {});

// K frames of a one-channel transport solved in one pass: column k of dy is
// frame k (one channel, every pixel valid), column k of dx what
// SolveDifferential(model, dy.col(k), {}, ...) gives for it. The product A^T
// dy is the same bits column by column (batched_product.h); the triangular
// solves and the backward-error check run on all columns at once (double:
// their results differ from one column's by rounding of order 1e-16 times
// the condition number), refinement decided per column with the same test.
// Frames with a non-finite pixel are refused (kBadInput): those go through
// SolveDifferential, which removes the pixels.
SolveStatus SolveDifferentialBatch(const Model& model, const Eigen::Ref<const Eigen::MatrixXf>& dy,
                                   Eigen::MatrixXd* dx, const SolveOptions& options = {});

// A^T dy with A converted to double a block of columns at a time (the
// accumulation ill-conditioned systems need; docs/STABILITY.md).
Eigen::MatrixXd CorrelateInDouble(const Eigen::MatrixXf& A, const Eigen::Ref<const Eigen::MatrixXf>& dy);

struct NonNegativeOptions {
  int max_iterations = 5000;
  // Stop when both the split residual ||x - z|| and the KKT residual
  // ||z - max(0, z - D^-1 (B z - b))|| (D = diag B) are below tolerance * ||z||.
  double tolerance = 1e-5;
};

struct NonNegativeReport {
  int iterations = 0;
  bool converged = false;
  double primal_residual = 0;  // ||x - z||
  double dual_residual = 0;    // the KKT residual above (in x units)
};

// Absolute estimate with x >= 0: minimises ||A x - y||^2 + the regulariser by
// ADMM on the split x = z, z >= 0 (Boyd et al. 2011, sec. 5.2). The x-update
// solves (B + rho I) with one factor per call, rho = sqrt(lambda_min
// lambda_max) of B. Stops when the residuals in NonNegativeOptions are below
// tolerance (checked every 10 iterations) or after max_iterations (reported
// in `report`, not an error).
SolveStatus EstimateNonNegative(const Model& model, const Eigen::Ref<const Eigen::MatrixXf>& y,
                                const std::vector<std::uint8_t>& valid, const NonNegativeOptions& options,
                                Eigen::MatrixXd* x, NonNegativeReport* report);

}  // namespace umbra
