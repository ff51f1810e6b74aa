// The model cache file written by `umbra build` and read by every solve:
// A (float32), the factor of B, index maps, lambdas, resolutions, camera,
// input settings and the scene hash.
//
// Layout (little-endian):
//   "UMBRAMDL"  u32 format_version  u32 conventions_version  u64 payload_bytes
//   payload (typed fields, see model_file.cc)
//   u64 FNV-1a checksum of the payload
// Loading refuses, with a message saying which: a file that is not a model,
// another format or conventions version, a truncated file, a checksum
// mismatch (bit flips), or inconsistent contents.
#pragma once

#include <string>

#include "estimator/model.h"

namespace umbra {

inline constexpr std::uint32_t kModelFormatVersion = 1;

class ModelFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Writes atomically (PATH.tmp, then rename). Throws ModelFileError.
std::uint64_t SaveModel(const Model& model, const std::string& path);  // returns the file's checksum
// Throws ModelFileError naming the file and the problem.
Model LoadModel(const std::string& path);
// True if `path` holds a loadable model whose scene hash equals `scene_hash`;
// `reason` says why not otherwise.
bool ModelIsUpToDate(const std::string& path, const std::string& scene_hash, std::string* reason);

// Bytes of each stored array, for `umbra inspect`.
struct ModelMemory {
  std::size_t transport_bytes = 0;  // A, float32
  std::size_t system_bytes = 0;     // B, double
  std::size_t factor_bytes = 0;     // L (+ D, P), double
  std::size_t index_bytes = 0;      // kept pixel/texel maps
  std::size_t Total() const { return transport_bytes + system_bytes + factor_bytes + index_bytes; }
};
ModelMemory MemoryOf(const Model& model);

}  // namespace umbra
