// A matrix kept on disk between runs under a 64-bit key: what start-up
// would otherwise recompute (the detector's noise propagation, about a
// second for the demo model, daemon/pipeline/filter.h).
//
// File: "UMBRAMXC", u32 version (2), u64 key, i64 rows, i64 cols, the entries
// column-major as bfloat16 (estimator/bf16_matrix.h; version 1 held float32
// and is refused, so the caller forms the matrix again), then a 64-bit
// checksum of everything before it (io/hash.h FastHash64: a cache is read at
// every start, so the check must cost milliseconds, not the model file's
// byte-wise FNV). Written atomically (io/atomic_file.h): a reader sees the
// old file or the new one.
#pragma once

#include <cstdint>
#include <string>

#include <Eigen/Core>

#include "estimator/bf16_matrix.h"

namespace umbra {

// Reads `path` into *m if it holds `key` with the given shape and a good
// checksum and only finite entries. false with *why set otherwise (missing
// file, another version, key or shape, corrupt): the caller recomputes.
// Never throws.
bool ReadMatrixCache(const std::string& path, std::uint64_t key, Eigen::Index rows, Eigen::Index cols,
                     Bf16Matrix* m, std::string* why);
// Writes it; throws std::runtime_error naming the file on failure.
void WriteMatrixCache(const std::string& path, std::uint64_t key, const Bf16Matrix& m);

}  // namespace umbra
