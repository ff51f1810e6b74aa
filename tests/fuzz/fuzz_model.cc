// libFuzzer target: the model cache file through umbra::LoadModel (io/model_file.h).
// The harness rewrites the header's payload size and the trailing FNV-1a
// checksum to match the mutated bytes (as model_file_test's Rehash does), so
// that mutations reach the payload's content checks instead of stopping at
// the checksum. Contract under test: any input either loads or throws a
// std::exception; a crash, sanitizer report, hang or abort is a finding.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <exception>
#include <vector>

#include "io/hash.h"
#include "io/model_file.h"
#include "tests/fuzz/fuzz_input.h"

namespace {

constexpr std::size_t kHeaderBytes = 8 + 4 + 4 + 8;  // magic, format, conventions, payload size

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::vector<std::uint8_t> bytes(data, data + size);
  if (bytes.size() >= kHeaderBytes + 8) {
    const std::uint64_t payload = bytes.size() - kHeaderBytes - 8;
    std::memcpy(bytes.data() + kHeaderBytes - 8, &payload, 8);
    std::uint32_t version;
    std::memcpy(&version, bytes.data() + 8, 4);
    const std::uint64_t sum = umbra::ModelChecksum(version, bytes.data() + kHeaderBytes, payload);
    std::memcpy(bytes.data() + bytes.size() - 8, &sum, 8);
  }
  const std::string path = umbra::fuzz::WriteInput(bytes.data(), bytes.size(), "model.umbra");
  try {
    (void)umbra::LoadModel(path);
  } catch (const std::exception&) {
  }
  return 0;
}
