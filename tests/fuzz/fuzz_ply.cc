// libFuzzer target: PLY meshes (ASCII and binary) through umbra::ReadPly (io/mesh_io.h).
// Contract under test: any input either loads or throws a std::exception
// (ConfigError / ModelFileError / std::runtime_error with context); a crash,
// sanitizer report, hang or abort is a finding (tests/fuzz/README.md).
#include <cstddef>
#include <cstdint>
#include <exception>

#include "io/mesh_io.h"
#include "tests/fuzz/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = umbra::fuzz::WriteInput(data, size, "mesh.ply");
  try {
    (void)umbra::ReadPly(path);
  } catch (const std::exception&) {
  }
  return 0;
}
