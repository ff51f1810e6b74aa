// A dense column-major matrix held in bfloat16: a float's sign, its 8-bit
// exponent and the top 7 bits of its mantissa, so half a float's memory with
// a float's range. For matrices whose entries feed sums of non-negative
// terms, where a relative error of 2^-8 (0.39 %) per entry is far below what
// the sum is used for: the detector's noise propagation G∘G (TexelNoise,
// estimator/detector.h) gives each texel's variance as such a sum, so the
// variance is within 0.39 % (its sigma within 0.2 %) of the float product's,
// while the matrix, as large as A, takes 35 MB instead of 71 MB for the demo
// model, in memory and in its cache file.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>

#include <Eigen/Core>

namespace umbra {

// Round to nearest, ties to even; a finite float too large for bfloat16
// gives the largest finite one, never infinity. NaN stays NaN.
std::uint16_t ToBfloat16(float f);
float FromBfloat16(std::uint16_t h);

// Move-only: it is as large as A, and shared by pointer where shared.
class Bf16Matrix {
 public:
  Bf16Matrix() = default;
  // rows x cols of zeros.
  Bf16Matrix(Eigen::Index rows, Eigen::Index cols);
  explicit Bf16Matrix(const Eigen::MatrixXf& m);
  // rows x cols left unset, for a reader that fills every entry (its pages
  // untouched until then, so that a huge-page hint can still apply).
  static Bf16Matrix Uninitialised(Eigen::Index rows, Eigen::Index cols);
  Bf16Matrix(Bf16Matrix&&) = default;
  Bf16Matrix& operator=(Bf16Matrix&&) = default;

  Eigen::Index rows() const { return rows_; }
  Eigen::Index cols() const { return cols_; }
  Eigen::Index size() const { return rows_ * cols_; }
  std::size_t bytes() const { return static_cast<std::size_t>(size()) * sizeof(std::uint16_t); }
  std::uint16_t* data() { return data_.get(); }
  const std::uint16_t* data() const { return data_.get(); }

  // Columns first .. first + block.cols() - 1 from a float block of rows() rows, rounded.
  void SetColumns(Eigen::Index first, const Eigen::MatrixXf& block);
  float operator()(Eigen::Index row, Eigen::Index col) const {
    return FromBfloat16(data_[static_cast<std::size_t>(col * rows_ + row)]);
  }
  Eigen::MatrixXf ToFloat() const;

  // M v in float, reading the matrix once, column by column (v: cols()).
  // Columns whose weight is 0 are skipped, so a zero weight never meets an
  // entry at all.
  Eigen::VectorXf Multiply(const Eigen::VectorXf& v) const;

  bool operator==(const Bf16Matrix& o) const;

 private:
  Eigen::Index rows_ = 0, cols_ = 0;
  std::unique_ptr<std::uint16_t[]> data_;
};

}  // namespace umbra
