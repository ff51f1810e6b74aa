// A matrix stored as 16-bit integers with one float scale per column, for
// the per-frame products that stream a whole operator from memory (A^T dy in
// the prefactored solve, P dy in the dense operator). Those products are
// bound by memory bandwidth, so halving the bytes of a float copy halves
// their time (docs/BENCHMARKS.md).
//
// Column j holds integers q_ij with s_j = max_i |a_ij| / 32767, rounded with
// error diffusion down the column (the rounding residual of entry i is
// carried into entry i + 1). Each entry is then within one step s_j of a_ij
// (2^-15 of its column's largest magnitude) and every partial sum of the
// errors within half a step, so the error of a product with a slowly varying
// y does not grow with the number of rows. Plain rounding does not have that
// property: a transport column repeats nearly the same value over many
// pixels (open ground sees the same sky), plain rounding repeats the same
// error, and those errors add coherently; on the demo model that made the
// solve deviate by 2e-3 from the exact one instead of 1e-5.
//
// In the prefactored solve the rounding of A^T dy is amplified by up to the
// condition number of B, so SolveDifferential uses this copy only for
// well-conditioned models (estimator/model.h, kFixed16Rcond).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace umbra {

class Fixed16Matrix {
 public:
  Fixed16Matrix() = default;
  // Throws std::invalid_argument if `a` has a non-finite entry.
  explicit Fixed16Matrix(const Eigen::MatrixXf& a);

  Eigen::Index rows() const { return rows_; }
  Eigen::Index cols() const { return cols_; }
  bool empty() const { return cols_ == 0; }
  std::size_t bytes() const { return data_.size() * sizeof(std::int16_t) + scale_.size() * sizeof(float); }

  // z = A^T y with float accumulation: y has rows() entries, z cols().
  void TransposeTimes(const float* y, float* z) const;
  // The same for the columns of y [rows() x K] into z [cols() x K].
  void TransposeTimes(const Eigen::Ref<const Eigen::MatrixXf>& y, Eigen::MatrixXf* z) const;
  // y = A x with float accumulation, reading the matrix once: x has cols()
  // entries, y rows(). Each entry is within one step of its column's
  // largest magnitude, so y is within sum_j |x_j| s_j of the float product.
  void Times(const float* x, float* y) const;
  // The same for the columns of x [cols() x K] into y [rows() x K].
  void Times(const Eigen::Ref<const Eigen::MatrixXf>& x, Eigen::MatrixXf* y) const;
  // Rows `rows` decoded, in double: [rows.size() x cols()].
  Eigen::MatrixXd DecodedRows(const std::vector<int>& rows) const;

  // The stored value of entry (i, j), s_j q_ij (exact in double).
  double Decoded(Eigen::Index i, Eigen::Index j) const {
    return static_cast<double>(scale_[static_cast<std::size_t>(j)]) *
           static_cast<double>(data_[static_cast<std::size_t>(j * stride_ + i)]);
  }
  // ||A - decoded||_F / ||A||_F, measured when made: small when the entries
  // of each column are of similar size, large when a few entries dwarf the
  // rest (their scale leaves the others few bits). SolveDifferential uses
  // the copy only below kFixed16MaxRelativeError (estimator/model.h).
  double relative_error() const { return relative_error_; }
  // One step relative to a column's largest magnitude (1 / 32767): the bound
  // of each entry's error; partial sums of the errors stay within half of it.
  static constexpr double kRelativeStep = 1.0 / 32767.0;

 private:
  Eigen::Index rows_ = 0, cols_ = 0;
  Eigen::Index stride_ = 0;          // rows rounded up to a multiple of 16 (zero padded)
  std::vector<std::int16_t> data_;   // column-major, stride_ entries per column
  std::vector<float> scale_;         // s_j
  double relative_error_ = 0;
};

}  // namespace umbra
