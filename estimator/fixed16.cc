#include "estimator/fixed16.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#if defined(__AVX512F__) && defined(__AVX512BW__)
#include <immintrin.h>
#define UMBRA_FIXED16_AVX512 1
#elif defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define UMBRA_FIXED16_AVX2 1
#endif

namespace umbra {

Fixed16Matrix::Fixed16Matrix(const Eigen::MatrixXf& a)
    : rows_(a.rows()), cols_(a.cols()), stride_((a.rows() + 15) / 16 * 16) {
  if (!a.allFinite()) throw std::invalid_argument("Fixed16Matrix: the matrix has non-finite entries");
  data_.assign(static_cast<std::size_t>(stride_ * cols_), 0);
  scale_.assign(static_cast<std::size_t>(cols_), 0.0f);
  double error2 = 0, norm2 = 0;
  for (Eigen::Index j = 0; j < cols_; ++j) {
    norm2 += a.col(j).cast<double>().squaredNorm();
    const float largest = a.col(j).cwiseAbs().maxCoeff();
    if (!(largest > 0)) continue;  // an all-zero column stays zero
    const float scale = largest / 32767.0f;
    // A column whose largest entry is below ~4.6e-41 (a denormal) has a scale that underflows to 0: 1 / 0 is
    // infinite, 0 * inf a NaN and its cast to int16 undefined (a model file the fuzz target made). Such a
    // column is below float's resolution for any scale: it is stored as zero, like an all-zero one.
    if (!(scale > 0)) continue;
    const double inverse = 1.0 / static_cast<double>(scale);
    std::int16_t* column = data_.data() + j * stride_;
    double carry = 0;  // |carry| <= 1/2: the clamp only bites at |v| > 32767.5
    for (Eigen::Index i = 0; i < rows_; ++i) {
      const double v = static_cast<double>(a(i, j)) * inverse + carry;
      const double q = std::clamp(std::round(v), -32767.0, 32767.0);
      carry = v - q;
      column[i] = static_cast<std::int16_t>(q);
      const double error = q * static_cast<double>(scale) - static_cast<double>(a(i, j));
      error2 += error * error;
    }
    scale_[static_cast<std::size_t>(j)] = scale;
  }
  relative_error_ = norm2 > 0 ? std::sqrt(error2 / norm2) : 0.0;
}

namespace {

// Dot products of `count` columns (stride apart, count <= 8) with y.
inline void DotColumns(const std::int16_t* columns, Eigen::Index stride, int count, Eigen::Index rows,
                       const float* y, float* out) {
#if defined(UMBRA_FIXED16_AVX512)
  // 16 entries per step; one accumulator per column keeps eight independent
  // FMA chains in flight (enough to hide the FMA latency).
  __m512 acc[8];
  for (int c = 0; c < 8; ++c) acc[c] = _mm512_setzero_ps();
  const Eigen::Index full = rows / 16 * 16;
  auto step = [&](Eigen::Index i, __m512 yv) {
    for (int c = 0; c < count; ++c) {
      const __m256i w = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(columns + c * stride + i));
      acc[c] = _mm512_fmadd_ps(_mm512_cvtepi32_ps(_mm512_cvtepi16_epi32(w)), yv, acc[c]);
    }
  };
  if (count == 8) {
    for (Eigen::Index i = 0; i < full; i += 16) {
      const __m512 yv = _mm512_loadu_ps(y + i);
#pragma GCC unroll 8
      for (int c = 0; c < 8; ++c) {
        const __m256i w = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(columns + c * stride + i));
        acc[c] = _mm512_fmadd_ps(_mm512_cvtepi32_ps(_mm512_cvtepi16_epi32(w)), yv, acc[c]);
      }
    }
  } else {
    for (Eigen::Index i = 0; i < full; i += 16) step(i, _mm512_loadu_ps(y + i));
  }
  if (full < rows) {
    // The padding rows of the columns are zero; y must not be read past its end.
    const __mmask16 mask = static_cast<__mmask16>((1u << (rows - full)) - 1u);
    step(full, _mm512_maskz_loadu_ps(mask, y + full));
  }
  for (int c = 0; c < count; ++c) out[c] = _mm512_reduce_add_ps(acc[c]);
#elif defined(UMBRA_FIXED16_AVX2)
  __m256 acc[8];
  for (int c = 0; c < 8; ++c) acc[c] = _mm256_setzero_ps();
  const Eigen::Index full = rows / 8 * 8;
  for (Eigen::Index i = 0; i < full; i += 8) {
    const __m256 yv = _mm256_loadu_ps(y + i);
    for (int c = 0; c < count; ++c) {
      const __m128i w = _mm_loadu_si128(reinterpret_cast<const __m128i*>(columns + c * stride + i));
      acc[c] = _mm256_fmadd_ps(_mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(w)), yv, acc[c]);
    }
  }
  for (int c = 0; c < count; ++c) {
    alignas(32) float lanes[8];
    _mm256_store_ps(lanes, acc[c]);
    float sum = 0;
    for (float v : lanes) sum += v;
    for (Eigen::Index i = full; i < rows; ++i) sum += static_cast<float>(columns[c * stride + i]) * y[i];
    out[c] = sum;
  }
#else
  for (int c = 0; c < count; ++c) {
    float lanes[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    const std::int16_t* column = columns + c * stride;
    for (Eigen::Index i = 0; i < rows; ++i) lanes[i % 8] += static_cast<float>(column[i]) * y[i];
    float sum = 0;
    for (float v : lanes) sum += v;
    out[c] = sum;
  }
#endif
}

}  // namespace

void Fixed16Matrix::TransposeTimes(const float* y, float* z) const {
  float dots[8];
  for (Eigen::Index j = 0; j < cols_; j += 8) {
    const int count = static_cast<int>(std::min<Eigen::Index>(8, cols_ - j));
    DotColumns(data_.data() + j * stride_, stride_, count, rows_, y, dots);
    for (int c = 0; c < count; ++c) z[j + c] = dots[c] * scale_[static_cast<std::size_t>(j + c)];
  }
}

void Fixed16Matrix::TransposeTimes(const Eigen::Ref<const Eigen::MatrixXf>& y, Eigen::MatrixXf* z) const {
  if (y.rows() != rows_)
    throw std::invalid_argument("Fixed16Matrix: the vector has " + std::to_string(y.rows()) + " rows, the matrix " +
                                std::to_string(rows_));
  z->resize(cols_, y.cols());
  // A Ref<const MatrixXf> has unit inner stride: each column is contiguous.
  for (Eigen::Index k = 0; k < y.cols(); ++k) TransposeTimes(y.col(k).data(), z->col(k).data());
}

void Fixed16Matrix::Times(const float* x, float* y) const {
  std::fill(y, y + rows_, 0.0f);
  // Four columns per pass over y (which stays in cache; the matrix streams once).
  std::vector<float> c;
  std::vector<const std::int16_t*> q;
  c.reserve(4);
  q.reserve(4);
  auto flush = [&] {
    const Eigen::Index n = rows_;
    switch (c.size()) {
      case 4: {
        const float c0 = c[0], c1 = c[1], c2 = c[2], c3 = c[3];
        const std::int16_t *q0 = q[0], *q1 = q[1], *q2 = q[2], *q3 = q[3];
        for (Eigen::Index i = 0; i < n; ++i)
          y[i] += c0 * static_cast<float>(q0[i]) + c1 * static_cast<float>(q1[i]) + c2 * static_cast<float>(q2[i]) +
                  c3 * static_cast<float>(q3[i]);
        break;
      }
      default:
        for (size_t k = 0; k < c.size(); ++k)
          for (Eigen::Index i = 0; i < n; ++i) y[i] += c[k] * static_cast<float>(q[k][i]);
    }
    c.clear();
    q.clear();
  };
  for (Eigen::Index j = 0; j < cols_; ++j) {
    const float coefficient = x[j] * scale_[static_cast<std::size_t>(j)];
    if (coefficient == 0.0f) continue;  // (a zero column, or x_j = 0: nothing to add)
    c.push_back(coefficient);
    q.push_back(data_.data() + j * stride_);
    if (c.size() == 4) flush();
  }
  flush();
}

void Fixed16Matrix::Times(const Eigen::Ref<const Eigen::MatrixXf>& x, Eigen::MatrixXf* y) const {
  if (x.rows() != cols_)
    throw std::invalid_argument("Fixed16Matrix: the vector has " + std::to_string(x.rows()) + " rows, the matrix " +
                                std::to_string(cols_) + " columns");
  y->resize(rows_, x.cols());
  for (Eigen::Index k = 0; k < x.cols(); ++k) Times(x.col(k).data(), y->col(k).data());
}

Eigen::MatrixXd Fixed16Matrix::DecodedRows(const std::vector<int>& rows) const {
  Eigen::MatrixXd out(static_cast<Eigen::Index>(rows.size()), cols_);
  for (size_t k = 0; k < rows.size(); ++k) {
    if (rows[k] < 0 || rows[k] >= rows_)
      throw std::invalid_argument("Fixed16Matrix: row " + std::to_string(rows[k]) + " of " + std::to_string(rows_));
    for (Eigen::Index j = 0; j < cols_; ++j) out(static_cast<Eigen::Index>(k), j) = Decoded(rows[k], j);
  }
  return out;
}

}  // namespace umbra
