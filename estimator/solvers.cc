#include "estimator/solvers.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <spdlog/fmt/fmt.h>

#include "estimator/regularizer.h"

namespace umbra {
namespace {

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

double Bytes(const Eigen::MatrixXf& m) { return static_cast<double>(m.size()) * sizeof(float); }

}  // namespace

const char* SolverKindName(SolverKind kind) {
  switch (kind) {
    case SolverKind::kCholesky: return "cholesky";
    case SolverKind::kCholeskyNoCheck: return "cholesky_nocheck";
    case SolverKind::kCholeskyDouble: return "cholesky_double";
    case SolverKind::kCholeskyFloat: return "cholesky_f32";
    case SolverKind::kDenseOperator: return "dense";
    case SolverKind::kDenseFloat: return "dense_f32";
    case SolverKind::kLowRank: return "lowrank";
    case SolverKind::kConjugateGradient: return "cg";
    case SolverKind::kGradientDescent: return "gd";
    case SolverKind::kRefactor: return "refactor";
  }
  return "?";
}

bool ParseSolverKind(const std::string& name, SolverKind* kind) {
  for (SolverKind k : {SolverKind::kCholesky, SolverKind::kCholeskyNoCheck, SolverKind::kCholeskyDouble,
                       SolverKind::kCholeskyFloat, SolverKind::kDenseOperator, SolverKind::kDenseFloat,
                       SolverKind::kLowRank, SolverKind::kConjugateGradient, SolverKind::kGradientDescent,
                       SolverKind::kRefactor})
    if (name == SolverKindName(k)) {
      *kind = k;
      return true;
    }
  return false;
}

std::vector<std::string> SolverOptions::Check(const Model& model) const {
  std::vector<std::string> errors;
  if (kind == SolverKind::kLowRank && !(rank >= 1 && rank <= model.kept_texels()))
    errors.push_back(fmt::format("rank: must be in [1, {}] (the kept texels) for the low-rank operator, got {}",
                                 model.kept_texels(), rank));
  if ((kind == SolverKind::kConjugateGradient || kind == SolverKind::kGradientDescent) && max_iterations < 1)
    errors.push_back(fmt::format("max_iterations: must be >= 1 for {}, got {}", SolverKindName(kind), max_iterations));
  if (!(tolerance >= 0 && tolerance < 1)) errors.push_back(fmt::format("tolerance: must be in [0, 1), got {}", tolerance));
  if (model.systems.empty() || model.transport.A.size() != model.systems.size())
    errors.push_back("model: has no factored system per transport channel");
  return errors;
}

std::string SolverOptions::Label() const {
  switch (kind) {
    case SolverKind::kLowRank: return fmt::format("lowrank_k{}", rank);
    case SolverKind::kConjugateGradient:
      return fmt::format("cg_it{}{}", max_iterations, warm_start ? "" : "_cold");
    case SolverKind::kGradientDescent: return fmt::format("gd_it{}", max_iterations);
    default: return SolverKindName(kind);
  }
}

bool DifferentialSolver::CheckFrame(const Eigen::Ref<const Eigen::MatrixXf>& dy, SolveStatus* status) const {
  if (dy.rows() != model_.kept_pixels()) {
    *status = {SolveCode::kBadInput,
               fmt::format("frame has {} kept-pixel rows, the model {}", dy.rows(), model_.kept_pixels())};
    return false;
  }
  if (dy.cols() < 1 || (model_.transport.channels == 3 && dy.cols() != 3)) {
    *status = {SolveCode::kBadInput,
               fmt::format("frame has {} channels; the model's transport has {} (an RGB transport needs RGB frames)",
                           dy.cols(), model_.transport.channels)};
    return false;
  }
  if (!dy.allFinite()) {
    *status = {SolveCode::kBadInput,
               fmt::format("{}: the frame has non-finite values; frames with invalid pixels need "
                           "SolveDifferential, which removes them exactly",
                           options_.Label())};
    return false;
  }
  return true;
}

bool DifferentialSolver::CheckBatch(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXf* dx,
                                    SolveStatus* status) const {
  if (model_.transport.channels != 1) {
    *status = {SolveCode::kBadInput, "batched solves need a one-channel transport (frames as columns)"};
    return false;
  }
  if (dy.rows() != model_.kept_pixels() || !dy.allFinite()) {
    dx->setZero(model_.kept_texels(), dy.cols());
    *status = {SolveCode::kBadInput, "the batch has the wrong number of rows or non-finite values"};
    return false;
  }
  return true;
}

SolveStatus DifferentialSolver::SolveBatch(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXf* dx) {
  if (model_.transport.channels != 1)
    return {SolveCode::kBadInput, "batched solves need a one-channel transport (frames as columns)"};
  dx->setZero(model_.kept_texels(), dy.cols());
  Eigen::MatrixXd one;
  for (Eigen::Index k = 0; k < dy.cols(); ++k) {
    const SolveStatus status = Solve(dy.col(k), &one);
    if (!status.ok()) {
      dx->setZero();
      return status;
    }
    dx->col(k) = one.col(0).cast<float>();
  }
  return {};
}

// ----------------------------------------------------------------- shared precomputations

struct SolverSystemShared {
  Eigen::MatrixXd inverse;   // B^-1, [N x N] double, symmetrised
  Eigen::MatrixXf pt;        // P^T = A B^-1, [M x N] column-major float (same layout as A)
  Fixed16Matrix compact_pt;  // P^T in 16-bit fixed point, one scale per texel
  Eigen::MatrixXd basis;     // left singular vectors of P, [N x N], by decreasing singular value
  Eigen::VectorXd sigma2;    // squared singular values of P, decreasing
  double lambda_max = 0;     // of B (power iteration)
};

struct SolverFactory::Shared {
  std::vector<SolverSystemShared> systems;

  const Eigen::MatrixXd& Inverse(const Model& model, int g) {
    SolverSystemShared& s = systems[g];
    if (s.inverse.size() == 0) {
      const auto n = static_cast<Eigen::Index>(model.kept_texels());
      s.inverse = Eigen::MatrixXd::Identity(n, n);
      model.systems[g].factor.SolveInPlace(&s.inverse);
      s.inverse = 0.5 * (s.inverse + s.inverse.transpose()).eval();
    }
    return s.inverse;
  }
  const Eigen::MatrixXf& OperatorTransposed(const Model& model, int g) {
    SolverSystemShared& s = systems[g];
    if (s.pt.size() == 0) {
      const Eigen::MatrixXd& inverse = Inverse(model, g);
      const Eigen::MatrixXf& A = model.transport.A[g];
      s.pt.resize(A.rows(), A.cols());
      // P^T = A B^-1 in double, by row blocks so that no double copy of A is made.
      constexpr Eigen::Index kBlock = 1024;
      Eigen::MatrixXd block, product;
      for (Eigen::Index r = 0; r < A.rows(); r += kBlock) {
        const Eigen::Index h = std::min(kBlock, A.rows() - r);
        block = A.middleRows(r, h).cast<double>();
        product.noalias() = block * inverse;
        s.pt.middleRows(r, h) = product.cast<float>();
      }
    }
    return s.pt;
  }
  const Fixed16Matrix& CompactOperatorTransposed(const Model& model, int g) {
    SolverSystemShared& s = systems[g];
    if (s.compact_pt.empty()) s.compact_pt = Fixed16Matrix(OperatorTransposed(model, g));
    return s.compact_pt;
  }
  const SolverSystemShared& Basis(const Model& model, int g) {
    SolverSystemShared& s = systems[g];
    if (s.basis.size() == 0) {
      const Eigen::MatrixXd& inverse = Inverse(model, g);
      // P P^T = B^-1 A^T A B^-1, in double from the exact A^T A.
      const Eigen::MatrixXd ata = NormalMatrix(model, g);
      Eigen::MatrixXd half(inverse.rows(), inverse.cols()), gram(inverse.rows(), inverse.cols());
      half.noalias() = ata * inverse;
      gram.noalias() = inverse * half;
      gram = 0.5 * (gram + gram.transpose()).eval();
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(gram);
      if (eigen.info() != Eigen::Success) throw NumericalError("low-rank operator: eigendecomposition of P P^T failed");
      s.basis = eigen.eigenvectors().rowwise().reverse();
      s.sigma2 = eigen.eigenvalues().reverse().cwiseMax(0.0);
    }
    return s;
  }
  double LambdaMax(const Model& model, int g) {
    SolverSystemShared& s = systems[g];
    if (s.lambda_max == 0) {
      const Eigen::MatrixXd& B = model.systems[g].B;
      Eigen::VectorXd v = Eigen::VectorXd::Ones(B.rows()), w;
      double lambda = 0;
      for (int i = 0; i < 200; ++i) {
        w.noalias() = B * v;
        const double next = v.dot(w) / v.squaredNorm();  // Rayleigh quotient
        v = w / w.norm();
        if (i > 10 && std::fabs(next - lambda) <= 1e-10 * next) {
          lambda = next;
          break;
        }
        lambda = next;
      }
      // Power iteration approaches lambda_max from below; 1/L stays below
      // 2/lambda_max (the stability limit) for any estimate above half of it.
      s.lambda_max = lambda;
    }
    return s.lambda_max;
  }
};

namespace {

// ----------------------------------------------------------------- Cholesky (SolveDifferential)
class CholeskySolver final : public DifferentialSolver {
 public:
  CholeskySolver(const Model& model, SolverOptions options) : DifferentialSolver(model, std::move(options)) {
    solve_options_.check_backward_error = options_.kind != SolverKind::kCholeskyNoCheck;
    solve_options_.product =
        options_.kind == SolverKind::kCholeskyFloat ? ProductPrecision::kFloat32 : ProductPrecision::kAuto;
    const double m = model.kept_pixels(), n = model.kept_texels();
    const double a_bytes = TransposeProductBytes(model, 0, solve_options_.product);
    // A once; each triangular solve reads half of L; the check reads half of B.
    cost_.bytes_per_frame = a_bytes + n * n * sizeof(double);
    cost_.flops_per_frame = 2 * m * n + 2 * n * n;
    cost_.operator_bytes = static_cast<std::size_t>(a_bytes + n * n / 2 * sizeof(double));
    if (solve_options_.check_backward_error) {
      cost_.bytes_per_frame += n * n / 2 * sizeof(double);
      cost_.flops_per_frame += 2 * n * n;
      cost_.operator_bytes += static_cast<std::size_t>(n * n / 2 * sizeof(double));
    }
  }
  SolveStatus Solve(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXd* dx) override {
    SolveStatus status;
    if (!CheckFrame(dy, &status)) {
      dx->setZero(model_.kept_texels(), std::max<Eigen::Index>(dy.cols(), 1));
      return status;
    }
    return SolveDifferential(model_, dy, {}, dx, solve_options_);
  }
  // K frames: one A^T dY product (GEMM) and two triangular solves with K
  // right-hand sides.
  SolveStatus SolveBatch(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXf* dx) override {
    if (model_.transport.channels != 1)
      return {SolveCode::kBadInput, "batched solves need a one-channel transport (frames as columns)"};
    SolveStatus status;
    if (!CheckFrame(dy.col(0), &status) || !dy.allFinite()) {
      dx->setZero(model_.kept_texels(), dy.cols());
      return status.ok() ? SolveStatus{SolveCode::kBadInput, "the batch has non-finite values"} : status;
    }
    Eigen::MatrixXf z(model_.kept_texels(), dy.cols());
    z.noalias() = model_.transport.A[0].transpose() * dy;
    Eigen::MatrixXd zd = z.cast<double>();
    model_.systems[0].factor.SolveInPlace(&zd);
    if (!zd.allFinite()) {
      dx->setZero(model_.kept_texels(), dy.cols());
      return {SolveCode::kNotFinite, "the solve produced non-finite values"};
    }
    *dx = zd.cast<float>();
    return {};
  }

 private:
  SolveOptions solve_options_;
};

// ----------------------------------------------------------------- Cholesky, A^T dy in double
class CholeskyDoubleSolver final : public DifferentialSolver {
 public:
  CholeskyDoubleSolver(const Model& model, SolverOptions options) : DifferentialSolver(model, std::move(options)) {
    const double m = model.kept_pixels(), n = model.kept_texels();
    cost_.bytes_per_frame = m * n * sizeof(float) + n * n * sizeof(double);
    cost_.flops_per_frame = 2 * m * n + 2 * n * n;
    cost_.operator_bytes = static_cast<std::size_t>(m * n * sizeof(float) + n * n / 2 * sizeof(double));
  }
  SolveStatus Solve(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXd* dx) override {
    SolveStatus status;
    dx->setZero(model_.kept_texels(), std::max<Eigen::Index>(dy.cols(), 1));
    if (!CheckFrame(dy, &status)) return status;
    for (std::size_t g = 0; g < model_.systems.size(); ++g) {
      for (Eigen::Index c = 0; c < dy.cols(); ++c) {
        if (Group(static_cast<int>(c)) != static_cast<int>(g)) continue;
        Eigen::MatrixXd z = CorrelateInDouble(model_.transport.A[g], dy.col(c));
        model_.systems[g].factor.SolveInPlace(&z);
        dx->col(c) = z.col(0);
      }
    }
    if (!dx->allFinite()) {
      dx->setZero();
      return {SolveCode::kNotFinite, "the solve produced non-finite values"};
    }
    return {};
  }
  SolveStatus SolveBatch(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXf* dx) override {
    SolveStatus status;
    if (!CheckBatch(dy, dx, &status)) return status;
    Eigen::MatrixXd z = CorrelateInDouble(model_.transport.A[0], dy);
    model_.systems[0].factor.SolveInPlace(&z);
    *dx = z.cast<float>();
    return {};
  }
};

// ----------------------------------------------------------------- dense operator P
class DenseOperatorSolver final : public DifferentialSolver {
 public:
  DenseOperatorSolver(const Model& model, SolverOptions options, SolverFactory::Shared* shared)
      : DifferentialSolver(model, std::move(options)) {
    const bool compact = options_.kind == SolverKind::kDenseOperator;
    for (std::size_t g = 0; g < model.systems.size(); ++g) {
      pt_.push_back(&shared->OperatorTransposed(model, static_cast<int>(g)));
      if (compact) compact_pt_.push_back(&shared->CompactOperatorTransposed(model, static_cast<int>(g)));
    }
    const double m = model.kept_pixels(), n = model.kept_texels();
    const double bytes = compact ? static_cast<double>(compact_pt_[0]->bytes()) : Bytes(*pt_[0]);
    cost_.bytes_per_frame = bytes;
    cost_.flops_per_frame = 2 * m * n;
    cost_.operator_bytes = static_cast<std::size_t>(bytes);
  }
  SolveStatus Solve(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXd* dx) override {
    SolveStatus status;
    dx->setZero(model_.kept_texels(), std::max<Eigen::Index>(dy.cols(), 1));
    if (!CheckFrame(dy, &status)) return status;
    Eigen::VectorXf z(model_.kept_texels());
    for (Eigen::Index c = 0; c < dy.cols(); ++c) {
      const int g = Group(static_cast<int>(c));
      if (!compact_pt_.empty()) {
        compact_pt_[g]->TransposeTimes(dy.col(c).data(), z.data());  // columns of dy are contiguous
      } else {
        z.noalias() = pt_[g]->transpose() * dy.col(c);
      }
      dx->col(c) = z.cast<double>();
    }
    return {};
  }
  SolveStatus SolveBatch(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXf* dx) override {
    SolveStatus status;
    if (!CheckBatch(dy, dx, &status)) return status;
    dx->resize(model_.kept_texels(), dy.cols());
    dx->noalias() = pt_[0]->transpose() * dy;
    return {};
  }

 private:
  std::vector<const Eigen::MatrixXf*> pt_;                // float P^T (batches, dense_f32)
  std::vector<const Fixed16Matrix*> compact_pt_;  // fixed-point P^T (dense's per-frame product)
};

// ----------------------------------------------------------------- low-rank operator U_k U_k^T P
class LowRankSolver final : public DifferentialSolver {
 public:
  LowRankSolver(const Model& model, SolverOptions options, SolverFactory::Shared* shared)
      : DifferentialSolver(model, std::move(options)) {
    const int k = options_.rank;
    for (std::size_t g = 0; g < model.systems.size(); ++g) {
      const SolverSystemShared& s = shared->Basis(model, static_cast<int>(g));
      const Eigen::MatrixXf& pt = shared->OperatorTransposed(model, static_cast<int>(g));
      Eigen::MatrixXf u = s.basis.leftCols(k).cast<float>();
      Eigen::MatrixXf gt(pt.rows(), k);  // (U_k^T P)^T = P^T U_k: [M x k]
      gt.noalias() = pt * u;
      u_.push_back(std::move(u));
      gt_.push_back(std::move(gt));
    }
    const double m = model.kept_pixels(), n = model.kept_texels();
    cost_.bytes_per_frame = (m + n) * k * sizeof(float);
    cost_.flops_per_frame = 2 * (m + n) * k;
    cost_.operator_bytes = static_cast<std::size_t>(Bytes(u_[0]) + Bytes(gt_[0]));
  }
  SolveStatus Solve(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXd* dx) override {
    SolveStatus status;
    dx->setZero(model_.kept_texels(), std::max<Eigen::Index>(dy.cols(), 1));
    if (!CheckFrame(dy, &status)) return status;
    Eigen::VectorXf c(options_.rank), z(model_.kept_texels());
    for (Eigen::Index col = 0; col < dy.cols(); ++col) {
      const int g = Group(static_cast<int>(col));
      c.noalias() = gt_[g].transpose() * dy.col(col);
      z.noalias() = u_[g] * c;
      dx->col(col) = z.cast<double>();
    }
    return {};
  }
  SolveStatus SolveBatch(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXf* dx) override {
    SolveStatus status;
    if (!CheckBatch(dy, dx, &status)) return status;
    Eigen::MatrixXf c(options_.rank, dy.cols());
    c.noalias() = gt_[0].transpose() * dy;
    dx->resize(model_.kept_texels(), dy.cols());
    dx->noalias() = u_[0] * c;
    return {};
  }

 private:
  std::vector<Eigen::MatrixXf> u_;   // U_k: [N x k]
  std::vector<Eigen::MatrixXf> gt_;  // P^T U_k: [M x k]
};

// ----------------------------------------------------------------- conjugate gradients
// Jacobi-preconditioned CG (Saad, "Iterative Methods for Sparse Linear
// Systems", alg. 9.1) on B dx = A^T dy with the stored double B.
class ConjugateGradientSolver final : public DifferentialSolver {
 public:
  ConjugateGradientSolver(const Model& model, SolverOptions options) : DifferentialSolver(model, std::move(options)) {
    for (const ChannelSystem& s : model.systems) inverse_diagonal_.push_back(s.B.diagonal().cwiseInverse());
    const double m = model.kept_pixels(), n = model.kept_texels(), it = options_.max_iterations;
    const double products = it + (options_.warm_start ? 1 : 0);  // + the initial residual
    cost_.bytes_per_frame = TransposeProductBytes(model, 0) + products * n * n * sizeof(double);
    cost_.flops_per_frame = 2 * m * n + products * 2 * n * n + it * 12 * n;
    cost_.operator_bytes = static_cast<std::size_t>(TransposeProductBytes(model, 0) + n * n * sizeof(double));
  }
  SolveStatus Solve(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXd* dx) override {
    SolveStatus status;
    const auto n = static_cast<Eigen::Index>(model_.kept_texels());
    if (!CheckFrame(dy, &status)) {
      dx->setZero(n, std::max<Eigen::Index>(dy.cols(), 1));
      return status;
    }
    if (!options_.warm_start || previous_.rows() != n || previous_.cols() != dy.cols())
      previous_.setZero(n, dy.cols());
    dx->resize(n, dy.cols());
    for (Eigen::Index c = 0; c < dy.cols(); ++c) {
      const int g = Group(static_cast<int>(c));
      const Eigen::MatrixXd& B = model_.systems[g].B;
      const Eigen::VectorXd& inv_diag = inverse_diagonal_[g];
      const Eigen::VectorXd b = TransposeProduct(model_, g, dy.col(c)).col(0);
      Eigen::VectorXd x = previous_.col(c), r = b, q(n);
      if (options_.warm_start) r.noalias() -= B * x;
      Eigen::VectorXd z = inv_diag.cwiseProduct(r), p = z;
      double rz = r.dot(z);
      const double stop = options_.tolerance * b.norm();
      for (int it = 0; it < options_.max_iterations; ++it) {
        if (options_.tolerance > 0 && r.norm() <= stop) break;
        q.noalias() = B * p;
        const double pq = p.dot(q);
        if (!(pq > 0)) break;  // converged to rounding (or lost positivity): keep x
        const double alpha = rz / pq;
        x += alpha * p;
        r -= alpha * q;
        z = inv_diag.cwiseProduct(r);
        const double rz_next = r.dot(z);
        p = z + (rz_next / rz) * p;
        rz = rz_next;
      }
      if (!x.allFinite()) {
        dx->setZero();
        previous_.setZero();
        return {SolveCode::kNotFinite, "conjugate gradients produced non-finite values"};
      }
      dx->col(c) = x;
    }
    previous_ = *dx;
    return {};
  }
  void Reset() override { previous_.resize(0, 0); }

 private:
  std::vector<Eigen::VectorXd> inverse_diagonal_;
  Eigen::MatrixXd previous_;  // the last frame's dx
};

// ----------------------------------------------------------------- gradient descent
class GradientDescentSolver final : public DifferentialSolver {
 public:
  GradientDescentSolver(const Model& model, SolverOptions options, SolverFactory::Shared* shared)
      : DifferentialSolver(model, std::move(options)) {
    for (std::size_t g = 0; g < model.systems.size(); ++g)
      step_.push_back(1.0 / shared->LambdaMax(model, static_cast<int>(g)));
    const double m = model.kept_pixels(), n = model.kept_texels(), it = options_.max_iterations;
    // From x = 0 the first gradient is -b: it - 1 products with B.
    cost_.bytes_per_frame = TransposeProductBytes(model, 0) + (it - 1) * n * n * sizeof(double);
    cost_.flops_per_frame = 2 * m * n + (it - 1) * 2 * n * n + it * 3 * n;
    cost_.operator_bytes = static_cast<std::size_t>(TransposeProductBytes(model, 0) + n * n * sizeof(double));
  }
  SolveStatus Solve(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXd* dx) override {
    SolveStatus status;
    const auto n = static_cast<Eigen::Index>(model_.kept_texels());
    dx->setZero(n, std::max<Eigen::Index>(dy.cols(), 1));
    if (!CheckFrame(dy, &status)) return status;
    for (Eigen::Index c = 0; c < dy.cols(); ++c) {
      const int g = Group(static_cast<int>(c));
      const Eigen::MatrixXd& B = model_.systems[g].B;
      const Eigen::VectorXd b = TransposeProduct(model_, g, dy.col(c)).col(0);
      // Minimises 1/2 x'Bx - b'x: x <- x - (B x - b) / L.
      Eigen::VectorXd x = step_[g] * b, gradient(n);
      for (int it = 1; it < options_.max_iterations; ++it) {
        gradient.noalias() = B * x;
        gradient -= b;
        x -= step_[g] * gradient;
      }
      if (!x.allFinite()) {
        dx->setZero();
        return {SolveCode::kNotFinite, "gradient descent produced non-finite values"};
      }
      dx->col(c) = x;
    }
    return {};
  }

 private:
  std::vector<double> step_;  // 1 / lambda_max(B) per system
};

// ----------------------------------------------------------------- refactor per frame
// What a naive implementation does: A^T A formed in double from A, B
// assembled and Cholesky-factored for every frame.
class RefactorSolver final : public DifferentialSolver {
 public:
  RefactorSolver(const Model& model, SolverOptions options) : DifferentialSolver(model, std::move(options)) {
    dtd_ = SmoothnessGram(model.transport.grid, model.transport.kept_texels);
    const double m = model.kept_pixels(), n = model.kept_texels();
    cost_.bytes_per_frame = m * n * (sizeof(float) + 2 * sizeof(double)) + 3 * n * n * sizeof(double);
    cost_.flops_per_frame = 2 * m * n * n + n * n * n / 3 + 2 * m * n + 2 * n * n;
    cost_.operator_bytes = static_cast<std::size_t>(m * n * sizeof(float));
  }
  SolveStatus Solve(const Eigen::Ref<const Eigen::MatrixXf>& dy, Eigen::MatrixXd* dx) override {
    SolveStatus status;
    const auto n = static_cast<Eigen::Index>(model_.kept_texels());
    dx->setZero(n, std::max<Eigen::Index>(dy.cols(), 1));
    if (!CheckFrame(dy, &status)) return status;
    const Regularization& reg = model_.regularization;
    for (std::size_t g = 0; g < model_.systems.size(); ++g) {
      const Eigen::MatrixXd a = model_.transport.A[g].cast<double>();
      Eigen::MatrixXd B(n, n);
      B.noalias() = a.transpose() * a;
      const double scale = B.diagonal().mean();
      B.noalias() += (reg.lambda_s * scale) * dtd_;
      B.diagonal().array() += reg.lambda_r * scale;
      Eigen::LLT<Eigen::MatrixXd> llt(B);
      if (llt.info() != Eigen::Success) {
        dx->setZero();
        return {SolveCode::kSingular, "refactor: the regularised system is not positive definite"};
      }
      for (Eigen::Index c = 0; c < dy.cols(); ++c) {
        if (Group(static_cast<int>(c)) != static_cast<int>(g)) continue;
        const Eigen::VectorXd b = a.transpose() * dy.col(c).cast<double>();
        dx->col(c) = llt.solve(b);
      }
    }
    if (!dx->allFinite()) {
      dx->setZero();
      return {SolveCode::kNotFinite, "the solve produced non-finite values"};
    }
    return {};
  }

 private:
  Eigen::MatrixXd dtd_;
};

}  // namespace

SolverFactory::SolverFactory(const Model& model) : model_(model), shared_(std::make_unique<Shared>()) {
  shared_->systems.resize(model.systems.size());
}

SolverFactory::~SolverFactory() = default;

std::unique_ptr<DifferentialSolver> SolverFactory::Make(const SolverOptions& options) {
  const std::vector<std::string> errors = options.Check(model_);
  if (!errors.empty()) {
    std::string message = "solver '" + options.Label() + "': ";
    for (std::size_t i = 0; i < errors.size(); ++i) message += (i ? "; " : "") + errors[i];
    throw std::invalid_argument(message);
  }
  const auto start = std::chrono::steady_clock::now();
  std::unique_ptr<DifferentialSolver> solver;
  switch (options.kind) {
    case SolverKind::kCholesky:
    case SolverKind::kCholeskyFloat:
    case SolverKind::kCholeskyNoCheck: solver = std::make_unique<CholeskySolver>(model_, options); break;
    case SolverKind::kCholeskyDouble: solver = std::make_unique<CholeskyDoubleSolver>(model_, options); break;
    case SolverKind::kDenseOperator:
    case SolverKind::kDenseFloat: solver = std::make_unique<DenseOperatorSolver>(model_, options, shared_.get()); break;
    case SolverKind::kLowRank: solver = std::make_unique<LowRankSolver>(model_, options, shared_.get()); break;
    case SolverKind::kConjugateGradient: solver = std::make_unique<ConjugateGradientSolver>(model_, options); break;
    case SolverKind::kGradientDescent:
      solver = std::make_unique<GradientDescentSolver>(model_, options, shared_.get());
      break;
    case SolverKind::kRefactor: solver = std::make_unique<RefactorSolver>(model_, options); break;
  }
  // setup_seconds: what making this solver took, shared parts included the first time.
  const double seconds = SecondsSince(start);
  solver->cost_.setup_seconds = seconds;
  return solver;
}

SolveStatus EstimateClippedUnconstrained(const Model& model, const Eigen::Ref<const Eigen::MatrixXf>& y,
                                         const std::vector<std::uint8_t>& valid, Eigen::MatrixXd* x) {
  const SolveStatus status = SolveDifferential(model, y, valid, x);
  if (status.ok()) *x = x->cwiseMax(0.0);
  return status;
}


Eigen::MatrixXd NormalMatrix(const Model& model, int system) {
  const ChannelSystem& sys = model.systems.at(static_cast<std::size_t>(system));
  Eigen::MatrixXd ata = sys.B;
  const Regularization& reg = model.regularization;
  if (reg.lambda_s > 0)
    ata.noalias() -= (reg.lambda_s * sys.scale) * SmoothnessGram(model.transport.grid, model.transport.kept_texels);
  ata.diagonal().array() -= reg.lambda_r * sys.scale;
  return ata;
}

LambdaPoint EvaluateLambdas(const Model& model, const Eigen::MatrixXd& ata, const Eigen::MatrixXd& dtd,
                            const Eigen::Ref<const Eigen::MatrixXf>& dy, double lambda_s, double lambda_r) {
  LambdaPoint point;
  point.lambda_s = lambda_s;
  point.lambda_r = lambda_r;
  const Eigen::MatrixXf& A = model.transport.A[0];
  const double scale = ata.diagonal().mean();
  Eigen::MatrixXd B = ata;
  B.noalias() += (lambda_s * scale) * dtd;
  B.diagonal().array() += lambda_r * scale;
  Eigen::LLT<Eigen::MatrixXd> llt(B);
  if (llt.info() != Eigen::Success || !(lambda_r > 0 || lambda_s > 0)) return point;
  point.rcond = llt.rcond();
  if (!(point.rcond > 1e-15)) return point;
  point.dx = llt.solve(CorrelateInDouble(A, dy));
  Eigen::MatrixXf residual = -dy;
  residual.noalias() += A * point.dx.cast<float>();
  const double m = static_cast<double>(dy.rows()), frames = static_cast<double>(dy.cols());
  const double rss = residual.cast<double>().squaredNorm();
  point.residual_norm = std::sqrt(rss);
  point.solution_norm = point.dx.norm();
  point.smoothness_norm = std::sqrt(std::max(0.0, (point.dx.transpose() * dtd * point.dx).trace()));
  point.effective_parameters = llt.solve(ata).trace();
  const double dof = m * frames - frames * point.effective_parameters;
  point.gcv = dof > 0 ? m * frames * rss / (dof * dof) : INFINITY;
  point.ok = point.dx.allFinite();
  return point;
}

}  // namespace umbra
