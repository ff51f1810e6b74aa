#include "estimator/bf16_matrix.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>

namespace umbra {
namespace {

// 8 lanes through GCC's (and clang's) vector extensions: two SSE registers in
// a portable build, one AVX register with -march=native. Every helper that
// takes or returns one is internal to this file (-Wno-psabi, CMakeLists.txt).
typedef float F8 __attribute__((vector_size(32)));
typedef std::uint16_t H8 __attribute__((vector_size(16)));
typedef std::uint32_t U8 __attribute__((vector_size(32)));

inline F8 Widen(const std::uint16_t* p) {
  H8 h;
  std::memcpy(&h, p, sizeof h);
  const U8 w = __builtin_convertvector(h, U8) << 16;
  F8 f;
  std::memcpy(&f, &w, sizeof f);
  return f;
}

inline F8 Broadcast(float x) { return F8{} + x; }

inline F8 LoadF(const float* p) {
  F8 f;
  std::memcpy(&f, p, sizeof f);
  return f;
}

inline void StoreF(float* p, const F8& f) { std::memcpy(p, &f, sizeof f); }

}  // namespace

std::uint16_t ToBfloat16(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, 4);
  if ((u & 0x7F800000u) == 0x7F800000u) {  // inf stays inf; NaN stays NaN (a mantissa bit kept)
    return static_cast<std::uint16_t>((u >> 16) | ((u & 0xFFFFu) != 0 ? 0x40u : 0u));
  }
  const std::uint32_t rounded = u + 0x7FFFu + ((u >> 16) & 1u);
  if ((rounded & 0x7F800000u) == 0x7F800000u)  // a finite value rounded up to infinity: the largest finite
    return static_cast<std::uint16_t>(((u >> 16) & 0x8000u) | 0x7F7Fu);
  return static_cast<std::uint16_t>(rounded >> 16);
}

float FromBfloat16(std::uint16_t h) {
  const std::uint32_t u = static_cast<std::uint32_t>(h) << 16;
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

Bf16Matrix::Bf16Matrix(Eigen::Index rows, Eigen::Index cols) : Bf16Matrix(Uninitialised(rows, cols)) {
  std::fill_n(data_.get(), static_cast<std::size_t>(size()), std::uint16_t{0});
}

Bf16Matrix Bf16Matrix::Uninitialised(Eigen::Index rows, Eigen::Index cols) {
  if (rows < 0 || cols < 0) throw std::invalid_argument("Bf16Matrix: negative size");
  Bf16Matrix m;
  m.rows_ = rows;
  m.cols_ = cols;
  m.data_.reset(new std::uint16_t[static_cast<std::size_t>(rows * cols)]);
  return m;
}

Bf16Matrix::Bf16Matrix(const Eigen::MatrixXf& m) : Bf16Matrix(Uninitialised(m.rows(), m.cols())) {
  SetColumns(0, m);
}

void Bf16Matrix::SetColumns(Eigen::Index first, const Eigen::MatrixXf& block) {
  if (block.rows() != rows_ || first < 0 || first + block.cols() > cols_)
    throw std::invalid_argument("Bf16Matrix::SetColumns: the block does not fit");
  std::uint16_t* out = data_.get() + first * rows_;
  const float* in = block.data();
  for (Eigen::Index i = 0; i < block.size(); ++i) out[i] = ToBfloat16(in[i]);
}

Eigen::MatrixXf Bf16Matrix::ToFloat() const {
  Eigen::MatrixXf m(rows_, cols_);
  for (Eigen::Index i = 0; i < size(); ++i) m.data()[i] = FromBfloat16(data_[static_cast<std::size_t>(i)]);
  return m;
}

bool Bf16Matrix::operator==(const Bf16Matrix& o) const {
  return rows_ == o.rows_ && cols_ == o.cols_ &&
         (size() == 0 || std::memcmp(data_.get(), o.data_.get(), bytes()) == 0);
}

Eigen::VectorXf Bf16Matrix::Multiply(const Eigen::VectorXf& v) const {
  if (v.size() != cols_) throw std::invalid_argument("Bf16Matrix::Multiply: the vector's size is not cols()");
  Eigen::VectorXf y = Eigen::VectorXf::Zero(rows_);
  float* out = y.data();
  const Eigen::Index whole = rows_ / 8 * 8;
  // Four columns at a time: one load and one store of y per 32 entries read.
  constexpr int kColumns = 4;
  for (Eigen::Index j0 = 0; j0 < cols_; j0 += kColumns) {
    const std::uint16_t* col[kColumns];
    float w[kColumns];
    int used = 0;
    for (Eigen::Index j = j0; j < std::min(j0 + kColumns, cols_); ++j) {
      if (v[j] == 0) continue;
      col[used] = data_.get() + j * rows_;
      w[used] = v[j];
      ++used;
    }
    if (used < kColumns) {  // a zero weight or the last columns: one column at a time
      for (int k = 0; k < used; ++k) {
        const F8 wk = Broadcast(w[k]);
        for (Eigen::Index i = 0; i < whole; i += 8) StoreF(out + i, LoadF(out + i) + Widen(col[k] + i) * wk);
        for (Eigen::Index i = whole; i < rows_; ++i) out[i] += FromBfloat16(col[k][i]) * w[k];
      }
      continue;
    }
    const F8 w0 = Broadcast(w[0]), w1 = Broadcast(w[1]), w2 = Broadcast(w[2]), w3 = Broadcast(w[3]);
    for (Eigen::Index i = 0; i < whole; i += 8) {
      const F8 sum = (Widen(col[0] + i) * w0 + Widen(col[1] + i) * w1) + (Widen(col[2] + i) * w2 + Widen(col[3] + i) * w3);
      StoreF(out + i, LoadF(out + i) + sum);
    }
    for (Eigen::Index i = whole; i < rows_; ++i)
      out[i] += (FromBfloat16(col[0][i]) * w[0] + FromBfloat16(col[1][i]) * w[1]) +
                (FromBfloat16(col[2][i]) * w[2] + FromBfloat16(col[3][i]) * w[3]);
  }
  return y;
}

}  // namespace umbra
