// The transport's correlation A^T Y for one frame or for many at once, with
// the same rounding either way.
//
// A replay solves K frames in one pass (one sweep over A for all of them
// instead of one per frame: the per-frame solve is bandwidth-bound, the
// batched one compute-bound). Its events must be those of the frame-by-frame
// path, and the correlation is where the two would part: its float rounding
// (about 1e-7 relative) is amplified by up to the condition number of B in
// dx, so a BLAS whose summation order depends on the number of columns
// (blocking, GEMV against GEMM) would make the two paths' maps differ by far
// more than their noise-free accuracy, and a threshold decision could flip.
//
// Here each entry Z(n, k) = sum_i A(i, n) Y(i, k) is summed in an order fixed
// by the row count alone: rows in chunks of kProductChunkRows, within a chunk
// 16 lane-wise float partial sums (row i in lane i mod 16) reduced by a fixed
// tree, the chunks' sums added in double in ascending order. Column k of Z is
// therefore bit for bit the same whether Y has one column or hundreds,
// whichever block it falls in and however many threads run.
#pragma once

#include <Eigen/Core>

namespace umbra {

inline constexpr Eigen::Index kProductChunkRows = 1024;

// Z = A^T Y: A [M x N] column-major float (a transport matrix), Y [M x K]
// (unit inner stride), Z resized to [N x K]. parallel: split the texels over
// TBB's threads (the result does not depend on it). Throws
// std::invalid_argument if the row counts differ.
void ReproducibleTransposeTimes(const Eigen::MatrixXf& A, const Eigen::Ref<const Eigen::MatrixXf>& Y,
                                Eigen::MatrixXd* Z, bool parallel = false);

}  // namespace umbra
