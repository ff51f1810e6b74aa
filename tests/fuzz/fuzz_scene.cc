// libFuzzer target: the scene YAML through umbra::LoadScene (io/scene_file.h). Seeds may name the side files tri.obj, tri.ply, tex.png, mask.png.
// Contract under test: any input either loads or throws a std::exception
// (ConfigError / ModelFileError / std::runtime_error with context); a crash,
// sanitizer report, hang or abort is a finding (tests/fuzz/README.md).
#include <cstddef>
#include <cstdint>
#include <exception>

#include "io/scene_file.h"
#include "tests/fuzz/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  umbra::fuzz::WriteSideFiles();
  const std::string path = umbra::fuzz::WriteInput(data, size, "scene.yaml");
  try {
    (void)umbra::LoadScene(path);
  } catch (const std::exception&) {
  }
  return 0;
}
