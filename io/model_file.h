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

// 2: the checksum is FastHash64 (io/hash.h); 1 (still read): FNV-1a.
inline constexpr std::uint32_t kModelFormatVersion = 2;
// The trailing checksum of a payload in the given format version (1 or 2).
std::uint64_t ModelChecksum(std::uint32_t format_version, const void* payload, std::size_t size);

class ModelFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Writes atomically (PATH.tmp, then rename). Throws ModelFileError.
std::uint64_t SaveModel(const Model& model, const std::string& path);  // returns the file's checksum
// Throws ModelFileError naming the file and the problem.
// derive_compact: make the 16-bit copy of A (Model::compact_a) now; a caller
// that re-regularises first (umbrad) may derive it after, only if used.
Model LoadModel(const std::string& path, bool derive_compact = true);
// True if `path` holds a loadable model whose scene hash equals `scene_hash`;
// `reason` says why not otherwise.
bool ModelIsUpToDate(const std::string& path, const std::string& scene_hash, std::string* reason);
// The same test on a model in hand (LoadModel's), so that a caller loads the file once.
bool ModelMatchesScene(const Model& model, const std::string& scene_hash, std::string* reason);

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
