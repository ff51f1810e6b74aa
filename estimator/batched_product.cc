#include "estimator/batched_product.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace umbra {
namespace {

// 16 floats: one AVX-512 register, two AVX2 ones in a portable build. GCC's
// vector extension gives the same lane-wise arithmetic on every ISA; this
// file is compiled with -ffp-contract=fast (estimator/CMakeLists.txt), so
// `acc += a * y` is one FMA wherever the CPU has it, in every block shape.
typedef float Lanes __attribute__((vector_size(64)));
constexpr int kLanes = 16;
constexpr int kTexelBlock = 4;  // texels (columns of A) per register block with many frames
constexpr int kWideTexelBlock = 8;  // ... with one frame: more independent FMA chains per loaded y
constexpr int kFrameBlock = 3;  // frames (columns of Y) per register block: 12 accumulators

inline Lanes Load(const float* p) {
  Lanes v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// The last, partial vector of a chunk: the missing lanes are zero, and adding
// 0 * 0 leaves an accumulator's lane exactly as it was.
inline Lanes LoadPartial(const float* p, int count) {
  Lanes v = {};
  std::memcpy(&v, p, sizeof(float) * static_cast<std::size_t>(count));
  return v;
}

// A fixed pairwise tree over the 16 lanes.
inline float Reduce(const Lanes& v) {
  float t[kLanes];
  std::memcpy(t, &v, sizeof t);
  for (int width = kLanes / 2; width >= 1; width /= 2)
    for (int l = 0; l < width; ++l) t[l] += t[l + width];
  return t[0];
}

// Rows [begin, end) of NT columns of A against NK columns of Y; each of the
// NT x NK sums goes through the same operations whatever NT and NK are.
template <int NT, int NK>
void Block(const float* const* a, const float* const* y, Eigen::Index begin, Eigen::Index end, double* const* z) {
  Lanes acc[NT][NK];
#pragma GCC unroll 8
  for (int t = 0; t < NT; ++t)
#pragma GCC unroll 3
    for (int k = 0; k < NK; ++k) acc[t][k] = Lanes{};
  const Eigen::Index full = begin + (end - begin) / kLanes * kLanes;
  for (Eigen::Index i = begin; i < full; i += kLanes) {
    Lanes yv[NK];
#pragma GCC unroll 3
    for (int k = 0; k < NK; ++k) yv[k] = Load(y[k] + i);
#pragma GCC unroll 8
    for (int t = 0; t < NT; ++t) {
      const Lanes av = Load(a[t] + i);
#pragma GCC unroll 3
      for (int k = 0; k < NK; ++k) acc[t][k] += av * yv[k];
    }
  }
  if (full < end) {
    const int count = static_cast<int>(end - full);
    Lanes yv[NK];
    for (int k = 0; k < NK; ++k) yv[k] = LoadPartial(y[k] + full, count);
    for (int t = 0; t < NT; ++t) {
      const Lanes av = LoadPartial(a[t] + full, count);
      for (int k = 0; k < NK; ++k) acc[t][k] += av * yv[k];
    }
  }
  for (int t = 0; t < NT; ++t)
    for (int k = 0; k < NK; ++k) z[t * NK + k][0] += static_cast<double>(Reduce(acc[t][k]));
}

template <int NT>
void FrameBlocks(const float* const* a, const Eigen::Ref<const Eigen::MatrixXf>& Y, Eigen::Index begin,
                 Eigen::Index end, Eigen::Index texel0, Eigen::MatrixXd* Z) {
  const Eigen::Index frames = Y.cols();
  for (Eigen::Index k0 = 0; k0 < frames; k0 += kFrameBlock) {
    const int nk = static_cast<int>(std::min<Eigen::Index>(kFrameBlock, frames - k0));
    const float* y[kFrameBlock];
    double* z[kWideTexelBlock * kFrameBlock];
    for (int k = 0; k < nk; ++k) y[k] = Y.col(k0 + k).data();
    for (int t = 0; t < NT; ++t)
      for (int k = 0; k < nk; ++k) z[t * nk + k] = &(*Z)(texel0 + t, k0 + k);
    switch (nk) {
      case 3: Block<NT, 3>(a, y, begin, end, z); break;
      case 2: Block<NT, 2>(a, y, begin, end, z); break;
      default: Block<NT, 1>(a, y, begin, end, z); break;
    }
  }
}

// Columns [n0, n0 + width) of A (width <= kWideTexelBlock) over rows [r0, r1).
void TexelBlock(const Eigen::MatrixXf& A, const Eigen::Ref<const Eigen::MatrixXf>& Y, Eigen::Index n0, int width,
                Eigen::Index r0, Eigen::Index r1, Eigen::MatrixXd* Z) {
  const int nt = static_cast<int>(std::min<Eigen::Index>(width, A.cols() - n0));
  const float* a[kWideTexelBlock];
  for (int t = 0; t < nt; ++t) a[t] = A.col(n0 + t).data();
  switch (nt) {
    case 8: FrameBlocks<8>(a, Y, r0, r1, n0, Z); break;
    case 7: FrameBlocks<7>(a, Y, r0, r1, n0, Z); break;
    case 6: FrameBlocks<6>(a, Y, r0, r1, n0, Z); break;
    case 5: FrameBlocks<5>(a, Y, r0, r1, n0, Z); break;
    case 4: FrameBlocks<4>(a, Y, r0, r1, n0, Z); break;
    case 3: FrameBlocks<3>(a, Y, r0, r1, n0, Z); break;
    case 2: FrameBlocks<2>(a, Y, r0, r1, n0, Z); break;
    default: FrameBlocks<1>(a, Y, r0, r1, n0, Z); break;
  }
}

// Texel blocks [block_begin, block_end) over every chunk of rows, the chunks
// of each entry in ascending order either way. A few frames: each texel
// block's columns streamed whole (long sequential reads); many: the chunk
// outermost, so that Y's chunk stays in cache while A streams past once.
void Texels(const Eigen::MatrixXf& A, const Eigen::Ref<const Eigen::MatrixXf>& Y, Eigen::Index block_begin,
            Eigen::Index block_end, Eigen::MatrixXd* Z) {
  const Eigen::Index rows = A.rows();
  if (Y.cols() == 1) {
    // Blocks of kTexelBlock, taken two at a time (the caller's ranges stay in units of kTexelBlock).
    for (Eigen::Index b = block_begin; b < block_end; b += 2) {
      const int width = static_cast<int>(std::min<Eigen::Index>(2, block_end - b)) * kTexelBlock;
      for (Eigen::Index r0 = 0; r0 < rows; r0 += kProductChunkRows)
        TexelBlock(A, Y, b * kTexelBlock, width, r0, std::min(rows, r0 + kProductChunkRows), Z);
    }
    return;
  }
  if (Y.cols() <= kFrameBlock) {
    for (Eigen::Index b = block_begin; b < block_end; ++b)
      for (Eigen::Index r0 = 0; r0 < rows; r0 += kProductChunkRows)
        TexelBlock(A, Y, b * kTexelBlock, kTexelBlock, r0, std::min(rows, r0 + kProductChunkRows), Z);
    return;
  }
  for (Eigen::Index r0 = 0; r0 < rows; r0 += kProductChunkRows)
    for (Eigen::Index b = block_begin; b < block_end; ++b)
      TexelBlock(A, Y, b * kTexelBlock, kTexelBlock, r0, std::min(rows, r0 + kProductChunkRows), Z);
}

}  // namespace

void ReproducibleTransposeTimes(const Eigen::MatrixXf& A, const Eigen::Ref<const Eigen::MatrixXf>& Y,
                                Eigen::MatrixXd* Z, bool parallel) {
  if (Y.rows() != A.rows())
    throw std::invalid_argument("ReproducibleTransposeTimes: Y has " + std::to_string(Y.rows()) + " rows, A " +
                                std::to_string(A.rows()));
  Z->setZero(A.cols(), Y.cols());
  const Eigen::Index blocks = (A.cols() + kTexelBlock - 1) / kTexelBlock;
  if (!parallel || Y.cols() < 2) {
    Texels(A, Y, 0, blocks, Z);
    return;
  }
  // Threads own disjoint texels: no entry is summed by two of them.
  tbb::parallel_for(tbb::blocked_range<Eigen::Index>(0, blocks, 8),
                    [&](const tbb::blocked_range<Eigen::Index>& r) { Texels(A, Y, r.begin(), r.end(), Z); });
}

}  // namespace umbra
