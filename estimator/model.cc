#include "estimator/model.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <sstream>

#include <Eigen/Cholesky>
#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include "estimator/batched_product.h"
#include "estimator/regularizer.h"

namespace umbra {
namespace {

std::shared_ptr<spdlog::logger> Logger() {
  auto logger = spdlog::get("solver");
  return logger ? logger : spdlog::default_logger();
}

// Below this reciprocal condition number no digit of a double solve is
// trustworthy; we refuse rather than emit noise.
constexpr double kRefuseRcond = 1e-15;
// Above this condition number a solve is still meaningful in double but
// amplifies noise strongly: warn.
constexpr double kWarnRcond = 1e-10;

}  // namespace

void Factor::SolveInPlace(Eigen::MatrixXd* rhs) const {
  if (kind == FactorKind::kLlt) {
    if (rhs->cols() <= 3) {
      // Column by column: Eigen takes its triangular matrix-vector path only
      // for compile-time vectors; its blocked matrix path is about 3x slower
      // for one right-hand side (0.36 vs 0.12 ms at N = 1088).
      for (Eigen::Index c = 0; c < rhs->cols(); ++c) {
        Eigen::Map<Eigen::VectorXd> column(rhs->col(c).data(), rhs->rows());
        L.triangularView<Eigen::Lower>().solveInPlace(column);
        L.triangularView<Eigen::Lower>().transpose().solveInPlace(column);
      }
      return;
    }
    L.triangularView<Eigen::Lower>().solveInPlace(*rhs);
    L.triangularView<Eigen::Lower>().transpose().solveInPlace(*rhs);
    return;
  }
  // B = P^T L D L^T P  =>  x = P^T L^-T D^-1 L^-1 P b (Eigen's LDLT convention).
  Eigen::Transpositions<Eigen::Dynamic> p(transpositions);
  *rhs = p * (*rhs);
  L.triangularView<Eigen::UnitLower>().solveInPlace(*rhs);
  rhs->array().colwise() /= d.array();
  L.triangularView<Eigen::UnitLower>().transpose().solveInPlace(*rhs);
  *rhs = p.transpose() * (*rhs);
}

Factor FactorSpd(const Eigen::MatrixXd& B, const std::string& what, std::string* note) {
  Factor f;
  if (!B.allFinite()) throw NumericalError(what + ": the system matrix has non-finite entries (bad transport?)");
  // In place in f.L (the same arithmetic as a separate LLT): a copy of L
  // less at the peak, 9.5 MB at the demo's N = 1088.
  f.L = B;
  Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> llt(f.L);
  if (llt.info() == Eigen::Success) {
    f.kind = FactorKind::kLlt;
    f.rcond = llt.rcond();
    if (!(f.rcond >= kRefuseRcond))
      throw NumericalError(fmt::format(
          "{}: the regularised system is numerically singular (estimated condition number {:.3g}, limit {:.0e}); "
          "raise regularization.lambda_r or lambda_s",
          what, 1.0 / f.rcond, 1.0 / kRefuseRcond));
    f.L.triangularView<Eigen::StrictlyUpper>().setZero();  // (B's upper half: L is lower triangular)
    if (note) *note = fmt::format("LLT, rcond {:.3g}", f.rcond);
    return f;
  }
  f.L.resize(0, 0);
  Logger()->warn("{}: Cholesky (LLT) failed: the matrix is not numerically positive definite; "
                 "falling back to pivoted LDLT",
                 what);
  Eigen::LDLT<Eigen::MatrixXd> ldlt(B);
  const double rcond = ldlt.info() == Eigen::Success ? ldlt.rcond() : 0.0;
  const double min_pivot = ldlt.info() == Eigen::Success ? ldlt.vectorD().minCoeff() : 0.0;
  Logger()->warn("{}: LDLT fallback: estimated condition number {:.3g}, smallest pivot {:.3g}", what,
                 rcond > 0 ? 1.0 / rcond : INFINITY, min_pivot);
  if (ldlt.info() != Eigen::Success || !(min_pivot > 0) || !(rcond >= kRefuseRcond))
    throw NumericalError(fmt::format(
        "{}: the regularised system is singular or indefinite (LLT failed, LDLT smallest pivot {:.3g}, "
        "estimated condition number {:.3g}); raise regularization.lambda_r (it must be > 0) or lambda_s",
        what, min_pivot, rcond > 0 ? 1.0 / rcond : INFINITY));
  f.kind = FactorKind::kLdlt;
  f.rcond = rcond;
  f.L = ldlt.matrixL();
  f.d = ldlt.vectorD();
  f.transpositions = ldlt.transpositionsP().indices();
  if (note) *note = fmt::format("LDLT fallback (LLT failed), rcond {:.3g}", f.rcond);
  return f;
}

void Model::DeriveCompactTransport() {
  compact_a.clear();
  for (const Eigen::MatrixXf& a : transport.A) compact_a.emplace_back(a);
}

ProductPrecision ResolvePrecision(const Model& model, int system, ProductPrecision requested) {
  if (model.float_transport_released) return ProductPrecision::kFixed16;  // the only copy left
  const bool has_compact = static_cast<int>(model.compact_a.size()) > system &&
                           model.compact_a[system].rows() == model.transport.A[system].rows() &&
                           model.compact_a[system].cols() == model.transport.A[system].cols();
  if (requested == ProductPrecision::kFixed16) return has_compact ? requested : ProductPrecision::kFloat32;
  if (requested != ProductPrecision::kAuto) return requested;
  const double rcond = model.systems[system].factor.rcond;
  if (rcond < kDoubleAccumulationRcond) return ProductPrecision::kFloat64;
  if (rcond >= kFixed16Rcond && has_compact && model.compact_a[system].relative_error() <= kFixed16MaxRelativeError)
    return ProductPrecision::kFixed16;
  return ProductPrecision::kFloat32;
}

Eigen::MatrixXd TransposeProduct(const Model& model, int system, const Eigen::Ref<const Eigen::MatrixXf>& y,
                                 ProductPrecision requested) {
  const Eigen::MatrixXf& A = model.transport.A[system];
  switch (ResolvePrecision(model, system, requested)) {
    case ProductPrecision::kFloat64: return CorrelateInDouble(A, y);
    case ProductPrecision::kFixed16: {
      Eigen::MatrixXf z;
      model.compact_a[system].TransposeTimes(y, &z);
      return z.cast<double>();
    }
    default: {
      // Each column's rounding is independent of how many there are
      // (batched_product.h): a batched replay gets this path's maps exactly.
      Eigen::MatrixXd z;
      ReproducibleTransposeTimes(A, y, &z, y.cols() > 1);
      return z;
    }
  }
}

double TransposeProductBytes(const Model& model, int system, ProductPrecision requested) {
  if (ResolvePrecision(model, system, requested) == ProductPrecision::kFixed16)
    return static_cast<double>(model.compact_a[system].bytes());
  return static_cast<double>(model.transport.A[system].size()) * sizeof(float);
}

std::string ReleaseFloatTransport(Model* model) {
  if (model->float_transport_released) return "";
  if (model->transport.A.empty() || model->compact_a.size() != model->transport.A.size() ||
      model->systems.size() != model->transport.A.size())
    return "no 16-bit copy of the transport";
  for (std::size_t c = 0; c < model->transport.A.size(); ++c) {
    const Fixed16Matrix& q = model->compact_a[c];
    if (q.rows() != model->transport.A[c].rows() || q.cols() != model->transport.A[c].cols())
      return "the 16-bit copy does not match the transport";
    if (q.relative_error() > kFixed16MaxRelativeError)
      return fmt::format("the 16-bit copy is not faithful enough (relative error {:.2g})", q.relative_error());
    if (model->systems[c].factor.rcond < kFixed16Rcond)
      return fmt::format("the system is too ill-conditioned for 16-bit products (condition {:.3g})",
                         1.0 / model->systems[c].factor.rcond);
  }
  // (new storage: a copy shared with another camera stays with it)
  model->transport.A.Reset(std::vector<Eigen::MatrixXf>(model->transport.A.size()));
  model->float_transport_released = true;
  return "";
}

Eigen::MatrixXd TransportRows(const Model& model, int system, const std::vector<int>& rows) {
  if (model.float_transport_released) return model.compact_a[static_cast<std::size_t>(system)].DecodedRows(rows);
  const Eigen::MatrixXf& A = model.transport.A[static_cast<std::size_t>(system)];
  Eigen::MatrixXd out(static_cast<Eigen::Index>(rows.size()), A.cols());
  for (std::size_t k = 0; k < rows.size(); ++k) out.row(static_cast<Eigen::Index>(k)) = A.row(rows[k]).cast<double>();
  return out;
}

Eigen::MatrixXf TransportTimes(const Model& model, int system, const Eigen::Ref<const Eigen::MatrixXf>& x) {
  if (model.float_transport_released) {
    Eigen::MatrixXf y;
    model.compact_a[static_cast<std::size_t>(system)].Times(x, &y);
    return y;
  }
  return model.transport.A[static_cast<std::size_t>(system)] * x;
}

double Model::ConditionEstimate() const {
  double worst = 0;
  for (const ChannelSystem& s : systems) worst = std::max(worst, s.factor.rcond > 0 ? 1.0 / s.factor.rcond : INFINITY);
  return worst;
}

ChannelSystem BuildChannelSystem(const Eigen::MatrixXf& A, const EnvGrid& grid, const std::vector<int>& kept_texels,
                                 const Regularization& reg, const std::string& what) {
  const std::vector<std::string> errors = reg.Check();
  if (!errors.empty()) throw std::invalid_argument(what + ": " + errors.front());
  ChannelSystem sys;
  const Eigen::MatrixXd a = A.cast<double>();
  const auto n = a.cols();
  sys.B.noalias() = a.transpose() * a;
  sys.scale = sys.B.diagonal().mean();
  if (!(sys.scale > 0)) throw NumericalError(what + ": A is zero: no kept texel lights any kept pixel");
  if (reg.lambda_s > 0) sys.B.noalias() += (reg.lambda_s * sys.scale) * SmoothnessGram(grid, kept_texels);
  sys.B.diagonal().array() += reg.lambda_r * sys.scale;
  (void)n;
  std::string note;
  sys.factor = FactorSpd(sys.B, what, &note);
  sys.b_norm = sys.B.norm();
  Logger()->info("{}: {} x {} system, s = {:.4g}, {}", what, sys.B.rows(), sys.B.cols(), sys.scale, note);
  if (sys.factor.rcond < kWarnRcond)
    Logger()->warn("{}: estimated condition number {:.3g} exceeds {:.0e}: solutions will amplify noise and model "
                   "error; consider raising regularization.lambda_r (now {:.3g}) or lambda_s (now {:.3g})",
                   what, 1.0 / sys.factor.rcond, 1.0 / kWarnRcond, reg.lambda_r, reg.lambda_s);
  return sys;
}

Model BuildModel(Transport transport, const Scene& scene) {
  Model model;
  model.regularization = scene.regularization;
  model.input = scene.input;
  model.camera = scene.camera;
  model.scene_hash = scene.hash;
  model.scene_source = scene.source;
  static const char* kChannelNames[3] = {"R", "G", "B"};
  for (int c = 0; c < transport.channels; ++c) {
    const std::string what =
        transport.channels == 1 ? std::string("model") : fmt::format("model channel {}", kChannelNames[c]);
    model.systems.push_back(
        BuildChannelSystem(transport.A[c], transport.grid, transport.kept_texels, scene.regularization, what));
    if (!model.factor_note.empty()) model.factor_note += "; ";
    model.factor_note += (model.systems.back().factor.kind == FactorKind::kLlt ? "LLT" : "LDLT fallback");
    model.factor_note += fmt::format(" rcond {:.3g}", model.systems.back().factor.rcond);
  }
  model.transport = std::move(transport);
  model.DeriveCompactTransport();
  return model;
}

Model WithRegularization(Model model, const Regularization& reg) {
  const std::vector<std::string> errors = reg.Check();
  if (!errors.empty()) throw std::invalid_argument(errors.front());
  const Regularization old = model.regularization;
  const Eigen::MatrixXd dtd = SmoothnessGram(model.transport.grid, model.transport.kept_texels);
  model.factor_note.clear();
  for (std::size_t c = 0; c < model.systems.size(); ++c) {
    ChannelSystem& sys = model.systems[c];
    const double s = sys.scale;
    sys.B.noalias() += ((reg.lambda_s - old.lambda_s) * s) * dtd;
    sys.B.diagonal().array() += (reg.lambda_r - old.lambda_r) * s;
    const std::string what = model.systems.size() == 1 ? std::string("model")
                                                       : fmt::format("model channel {}", "RGB"[c]);
    std::string note;
    sys.factor = FactorSpd(sys.B, what + fmt::format(" at lambda_s {:g}, lambda_r {:g}", reg.lambda_s, reg.lambda_r),
                           &note);
    sys.b_norm = sys.B.norm();
    if (!model.factor_note.empty()) model.factor_note += "; ";
    model.factor_note += (sys.factor.kind == FactorKind::kLlt ? "LLT" : "LDLT fallback");
    model.factor_note += fmt::format(" rcond {:.3g}", sys.factor.rcond);
  }
  model.regularization = reg;
  return model;
}

namespace {

// Validates the right-hand side and collects the excluded pixels (valid == 0
// or any non-finite channel). Returns false with `status` set on bad input.
bool PrepareRhs(const Model& model, const Eigen::Ref<const Eigen::MatrixXf>& y, const std::vector<std::uint8_t>& valid,
                std::vector<int>* excluded, SolveStatus* status) {
  const int m = model.kept_pixels();
  if (y.rows() != m) {
    *status = {SolveCode::kBadInput, fmt::format("frame has {} kept-pixel rows, the model {}", y.rows(), m)};
    return false;
  }
  if (y.cols() < 1 || (model.transport.channels == 3 && y.cols() != 3)) {
    *status = {SolveCode::kBadInput,
               fmt::format("frame has {} channels; the model's transport has {} (an RGB transport needs RGB frames)",
                           y.cols(), model.transport.channels)};
    return false;
  }
  if (!valid.empty() && static_cast<int>(valid.size()) != m) {
    *status = {SolveCode::kBadInput, "valid mask size does not match the kept pixels"};
    return false;
  }
  for (int i = 0; i < m; ++i)
    if ((!valid.empty() && valid[i] == 0) || !y.row(i).allFinite()) excluded->push_back(i);
  if (static_cast<int>(excluded->size()) == m) {
    *status = {SolveCode::kNoValidPixels, "every kept pixel of the frame is saturated or invalid"};
    return false;
  }
  status->excluded_pixels = static_cast<int>(excluded->size());
  return true;
}

// z = A^T y over valid pixels for the frame columns `cols` of system g
// (TransposeProduct). The frame is read in place; a copy is made only to
// pick columns of an RGB frame or to zero excluded pixels (this runs per
// frame: large temporaries here showed up as page faults in a profile).
Eigen::MatrixXd Correlate(const Model& model, int g, const Eigen::Ref<const Eigen::MatrixXf>& dy,
                          const std::vector<int>& cols, const std::vector<int>& excluded, ProductPrecision requested) {
  if (excluded.empty()) {
    if (cols.size() == 1) return TransposeProduct(model, g, dy.col(cols[0]), requested);
    bool all = static_cast<Eigen::Index>(cols.size()) == dy.cols();
    for (std::size_t k = 0; all && k < cols.size(); ++k) all = cols[k] == static_cast<int>(k);
    if (all) return TransposeProduct(model, g, dy, requested);
  }
  Eigen::MatrixXf y(dy.rows(), static_cast<Eigen::Index>(cols.size()));
  for (std::size_t k = 0; k < cols.size(); ++k) y.col(static_cast<Eigen::Index>(k)) = dy.col(cols[k]);
  for (int i : excluded) y.row(i).setZero();
  return TransposeProduct(model, g, y, requested);
}
// B without the excluded pixels' rows of A (`bad`, TransportRows): exact removal from A^T A.
Eigen::MatrixXd Downdated(const ChannelSystem& sys, const Eigen::MatrixXd& bad) {
  Eigen::MatrixXd B = sys.B;
  B.noalias() -= bad.transpose() * bad;
  return B;
}

// Runs `solve(group_channel, columns)` per transport channel group.
template <typename Fn>
SolveStatus ForEachGroup(const Model& model, int frame_channels, Fn fn) {
  SolveStatus status;
  if (model.transport.channels == 1) {
    std::vector<int> cols(frame_channels);
    for (int c = 0; c < frame_channels; ++c) cols[c] = c;
    return fn(0, cols);
  }
  for (int c = 0; c < 3; ++c) {
    status = fn(c, std::vector<int>{c});
    if (!status.ok()) return status;
  }
  return status;
}

}  // namespace

const char* ExclusionName(Exclusion e) {
  switch (e) {
    case Exclusion::kNone: return "none";
    case Exclusion::kWoodbury: return "Woodbury update";
    case Exclusion::kRefactor: return "refactor";
    case Exclusion::kZeroRhs: return "zeroed right-hand side";
  }
  return "?";
}

namespace {

// Solves (B - U^T U) x = z with B's factor, U = A_bad [k x N], by the
// Woodbury identity:
//   (B - U^T U)^-1 = B^-1 + B^-1 U^T (I - U B^-1 U^T)^-1 U B^-1.
// The capacitance C = I - U B^-1 U^T is SPD (its eigenvalues are one minus
// the excluded pixels' leverages, positive while B - U^T U is). ok() is
// false if C is too ill-conditioned for the result to match a refactor
// (rcond below 1e-8): the caller refactors instead.
class WoodburySolver {
 public:
  // bad: the excluded pixels' rows of A (TransportRows), U.
  WoodburySolver(const ChannelSystem& sys, const Eigen::MatrixXd& bad) : sys_(sys) {
    Ut_ = bad.transpose();  // U^T: [N x k]
    W_ = Ut_;  // B^-1 U^T
    sys.factor.SolveInPlace(&W_);
    Eigen::MatrixXd C = -Ut_.transpose() * W_;
    C.diagonal().array() += 1.0;
    llt_.compute(C);
    ok_ = llt_.info() == Eigen::Success && llt_.rcond() >= 1e-8;
  }
  bool ok() const { return ok_; }
  void SolveInPlace(Eigen::MatrixXd* z) const {
    sys_.factor.SolveInPlace(z);  // x0 = B^-1 z
    Eigen::MatrixXd s = Ut_.transpose() * (*z);  // U x0
    s = llt_.solve(s);
    z->noalias() += W_ * s;
  }

 private:
  const ChannelSystem& sys_;
  Eigen::MatrixXd Ut_, W_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
  bool ok_ = false;
};

}  // namespace

SolveStatus SolveDifferential(const Model& model, const Eigen::Ref<const Eigen::MatrixXf>& dy,
                              const std::vector<std::uint8_t>& valid, Eigen::MatrixXd* dx,
                              const SolveOptions& options) {
  SolveStatus status;
  std::vector<int> excluded;
  if (!PrepareRhs(model, dy, valid, &excluded, &status)) return status;
  dx->setZero(model.kept_texels(), dy.cols());
  const int excluded_count = status.excluded_pixels;
  Exclusion method = Exclusion::kNone;
  double backward_error = 0;
  bool refined = false;
  status = ForEachGroup(model, static_cast<int>(dy.cols()), [&](int g, const std::vector<int>& cols) -> SolveStatus {
    const ChannelSystem& sys = model.systems[g];
    const Eigen::MatrixXd rhs = Correlate(model, g, dy, cols, excluded, options.product);
    const int k = static_cast<int>(excluded.size());
    // Picks the path once; `solve` then applies it to any right-hand side
    // (the refinement step reuses it).
    Exclusion path = Exclusion::kNone;
    Factor refactored;
    std::unique_ptr<WoodburySolver> woodbury;
    Eigen::MatrixXd bad;  // the excluded pixels' rows of A [k x N]
    if (k > 0) {
      if (k > options.max_woodbury_rank && !options.refactor_above_rank) {
        path = Exclusion::kZeroRhs;
      } else {
        bad = TransportRows(model, g, excluded);
        if (k <= options.max_woodbury_rank) woodbury = std::make_unique<WoodburySolver>(sys, bad);
        if (woodbury && woodbury->ok()) {
          path = Exclusion::kWoodbury;
        } else {
          path = Exclusion::kRefactor;
          try {
            refactored = FactorSpd(Downdated(sys, bad), "model without excluded pixels");
          } catch (const NumericalError& e) {
            return {SolveCode::kSingular, e.what()};
          }
        }
      }
    }
    method = path;
    auto solve = [&](Eigen::MatrixXd* b) {
      switch (path) {
        case Exclusion::kNone:
        case Exclusion::kZeroRhs: sys.factor.SolveInPlace(b); break;
        case Exclusion::kWoodbury: woodbury->SolveInPlace(b); break;
        case Exclusion::kRefactor: refactored.SolveInPlace(b); break;
      }
    };
    Eigen::MatrixXd z = rhs;
    solve(&z);
    if (options.check_backward_error && z.allFinite()) {
      // The system actually solved: B, minus the excluded rows' A^T A
      // unless their right-hand side was only zeroed.
      auto residual = [&](const Eigen::MatrixXd& x) {
        Eigen::MatrixXd r = rhs;
        // B is symmetric: reading one triangle halves the bytes of the check.
        for (Eigen::Index c = 0; c < x.cols(); ++c) r.col(c).noalias() -= sys.B.selfadjointView<Eigen::Lower>() * x.col(c);
        if (path == Exclusion::kWoodbury || path == Exclusion::kRefactor) r.noalias() += bad.transpose() * (bad * x);
        return r;
      };
      const double b_norm = sys.b_norm > 0 ? sys.b_norm : sys.B.norm();  // Frobenius: bounds the 2-norm
      auto backward = [&](const Eigen::MatrixXd& x, const Eigen::MatrixXd& r) {
        const double denominator = b_norm * x.norm() + rhs.norm();
        return denominator > 0 ? r.norm() / denominator : 0.0;
      };
      Eigen::MatrixXd r = residual(z);
      double error = backward(z, r);
      if (error > options.refine_above) {
        solve(&r);
        z += r;
        error = backward(z, residual(z));
        refined = true;
      }
      backward_error = std::max(backward_error, error);
    }
    if (!z.allFinite()) return {SolveCode::kNotFinite, "the solve produced non-finite values"};
    for (size_t c = 0; c < cols.size(); ++c) dx->col(cols[c]) = z.col(static_cast<Eigen::Index>(c));
    return {};
  });
  status.excluded_pixels = excluded_count;
  status.exclusion = method;
  status.backward_error = backward_error;
  status.refined = refined;
  if (!status.ok()) dx->setZero();
  return status;
}

SolveStatus SolveDifferentialBatch(const Model& model, const Eigen::Ref<const Eigen::MatrixXf>& dy,
                                   Eigen::MatrixXd* dx, const SolveOptions& options) {
  if (model.transport.channels != 1)
    return {SolveCode::kBadInput, "SolveDifferentialBatch needs a one-channel transport"};
  SolveStatus status;
  std::vector<int> excluded;
  if (!PrepareRhs(model, dy, {}, &excluded, &status)) return status;
  if (!excluded.empty())
    return {SolveCode::kBadInput, fmt::format("a batch frame has {} non-finite pixels", excluded.size())};
  const ChannelSystem& sys = model.systems[0];
  const Eigen::MatrixXd rhs = TransposeProduct(model, 0, dy, options.product);
  Eigen::MatrixXd z = rhs;
  sys.factor.SolveInPlace(&z);
  double backward_error = 0;
  bool refined = false;
  if (options.check_backward_error && z.allFinite()) {
    const double b_norm = sys.b_norm > 0 ? sys.b_norm : sys.B.norm();
    // The frame path's test, column by column: ||r|| / (||B|| ||x|| + ||z||).
    auto errors = [&](const Eigen::MatrixXd& x, const Eigen::MatrixXd& b, Eigen::MatrixXd* r) {
      *r = b;
      r->noalias() -= sys.B.selfadjointView<Eigen::Lower>() * x;
      Eigen::VectorXd e(x.cols());
      for (Eigen::Index c = 0; c < x.cols(); ++c) {
        const double denominator = b_norm * x.col(c).norm() + b.col(c).norm();
        e[c] = denominator > 0 ? r->col(c).norm() / denominator : 0.0;
      }
      return e;
    };
    Eigen::MatrixXd r;
    Eigen::VectorXd error = errors(z, rhs, &r);
    std::vector<Eigen::Index> refine;
    for (Eigen::Index c = 0; c < z.cols(); ++c)
      if (error[c] > options.refine_above) refine.push_back(c);
    if (!refine.empty()) {
      Eigen::MatrixXd step(z.rows(), static_cast<Eigen::Index>(refine.size())), x, b;
      x.resize(z.rows(), step.cols());
      b.resize(z.rows(), step.cols());
      for (std::size_t j = 0; j < refine.size(); ++j) step.col(static_cast<Eigen::Index>(j)) = r.col(refine[j]);
      sys.factor.SolveInPlace(&step);
      for (std::size_t j = 0; j < refine.size(); ++j) {
        z.col(refine[j]) += step.col(static_cast<Eigen::Index>(j));
        x.col(static_cast<Eigen::Index>(j)) = z.col(refine[j]);
        b.col(static_cast<Eigen::Index>(j)) = rhs.col(refine[j]);
      }
      const Eigen::VectorXd after = errors(x, b, &r);
      for (std::size_t j = 0; j < refine.size(); ++j) error[refine[j]] = after[static_cast<Eigen::Index>(j)];
      refined = true;
    }
    backward_error = error.size() ? error.maxCoeff() : 0.0;
  }
  if (!z.allFinite()) {
    dx->setZero(model.kept_texels(), dy.cols());
    return {SolveCode::kNotFinite, "the solve produced non-finite values"};
  }
  *dx = std::move(z);
  status.backward_error = backward_error;
  status.refined = refined;
  return status;
}

SolveStatus EstimateNonNegative(const Model& model, const Eigen::Ref<const Eigen::MatrixXf>& y,
                                const std::vector<std::uint8_t>& valid, const NonNegativeOptions& options,
                                Eigen::MatrixXd* x_out, NonNegativeReport* report) {
  SolveStatus status;
  std::vector<int> excluded;
  if (!PrepareRhs(model, y, valid, &excluded, &status)) return status;
  x_out->setZero(model.kept_texels(), y.cols());
  NonNegativeReport total;
  total.converged = true;
  const int excluded_count = status.excluded_pixels;
  status = ForEachGroup(model, static_cast<int>(y.cols()), [&](int g, const std::vector<int>& cols) -> SolveStatus {
    const ChannelSystem& sys = model.systems[g];
    // The ADMM iterations re-use b many times: its accuracy matters more than one product's cost.
    const Eigen::MatrixXd b = Correlate(model, g, y, cols, excluded,
                                        sys.factor.rcond < kDoubleAccumulationRcond ? ProductPrecision::kFloat64
                                                                                   : ProductPrecision::kFloat32);
    Eigen::MatrixXd B = excluded.empty() ? sys.B : Downdated(sys, TransportRows(model, g, excluded));
    // rho = sqrt(lambda_min lambda_max) of B balances ADMM's convergence over
    // the spectrum (Ghadimi et al., "Optimal parameter selection for ADMM",
    // 2015, for quadratic objectives); lambda_max by power iteration,
    // lambda_min by inverse power iteration with B's own factor.
    double rho;
    try {
      const Factor fb = excluded.empty() ? sys.factor : FactorSpd(B, "model without excluded pixels");
      Eigen::MatrixXd v = Eigen::MatrixXd::Ones(B.rows(), 1), w;
      double lambda_max = 0, lambda_min_inv = 0;
      for (int i = 0; i < 30; ++i) {
        w.noalias() = B * v;
        lambda_max = w.norm() / v.norm();
        v = w / w.norm();
      }
      v.setOnes();
      for (int i = 0; i < 30; ++i) {
        w = v;
        fb.SolveInPlace(&w);
        lambda_min_inv = w.norm() / v.norm();
        v = w / w.norm();
      }
      rho = std::sqrt(lambda_max / lambda_min_inv);
      if (!(rho > 0) || !std::isfinite(rho)) rho = B.diagonal().mean();
      B.diagonal().array() += rho;
    } catch (const NumericalError& e) {
      return {SolveCode::kSingular, e.what()};
    }
    Factor f;
    try {
      f = FactorSpd(B, "ADMM system (B + rho I)");
    } catch (const NumericalError& e) {
      return {SolveCode::kSingular, e.what()};
    }
    B.diagonal().array() -= rho;
    const Eigen::Index n = b.rows(), k = b.cols();
    const Eigen::ArrayXd diag = B.diagonal().array();
    Eigen::MatrixXd x = Eigen::MatrixXd::Zero(n, k), z = x, u = x, gradient;
    int it = 0;
    bool converged = false;
    double r_norm = 0, s_norm = 0;
    for (; it < options.max_iterations; ++it) {
      x = b + rho * (z - u);
      f.SolveInPlace(&x);
      z = (x + u).cwiseMax(0.0);
      u += x - z;
      if (it % 10 != 9) continue;
      // Stopping rule: the KKT conditions of min 1/2 z'Bz - b'z, z >= 0, as
      // the Jacobi-scaled natural residual ||z - max(0, z - D^-1 (Bz - b))||
      // relative to ||z||, together with the split residual ||x - z||.
      gradient.noalias() = B * z;
      gradient -= b;
      Eigen::MatrixXd step = z - (z - (gradient.array().colwise() / diag).matrix()).cwiseMax(0.0);
      r_norm = (x - z).norm();
      s_norm = step.norm();
      const double scale = std::max(z.norm(), 1e-300);
      if (r_norm <= options.tolerance * scale && s_norm <= options.tolerance * scale) {
        converged = true;
        ++it;
        break;
      }
    }
    if (!z.allFinite()) return {SolveCode::kNotFinite, "the non-negative solve produced non-finite values"};
    for (Eigen::Index c = 0; c < k; ++c) x_out->col(cols[c]) = z.col(c);
    total.iterations = std::max(total.iterations, it);
    total.converged = total.converged && converged;
    total.primal_residual = std::max(total.primal_residual, r_norm);
    total.dual_residual = std::max(total.dual_residual, s_norm);
    return {};
  });
  status.excluded_pixels = excluded_count;
  if (report) *report = total;
  if (!status.ok()) x_out->setZero();
  return status;
}

}  // namespace umbra

namespace umbra {

Eigen::MatrixXd CorrelateInDouble(const Eigen::MatrixXf& A, const Eigen::Ref<const Eigen::MatrixXf>& dy) {
  const Eigen::MatrixXd yd = dy.cast<double>();
  Eigen::MatrixXd z(A.cols(), dy.cols());
  constexpr Eigen::Index kBlock = 64;  // columns of A converted at a time
  Eigen::MatrixXd block;
  for (Eigen::Index j = 0; j < A.cols(); j += kBlock) {
    const Eigen::Index w = std::min(kBlock, A.cols() - j);
    block = A.middleCols(j, w).cast<double>();
    z.middleRows(j, w).noalias() = block.transpose() * yd;
  }
  return z;
}

}  // namespace umbra
