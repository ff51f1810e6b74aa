// libFuzzer target: recording.yaml through umbra::LoadRecordingYaml (io/recording.h).
// Contract under test: any input either loads or throws a std::exception
// (ConfigError / ModelFileError / std::runtime_error with context); a crash,
// sanitizer report, hang or abort is a finding (tests/fuzz/README.md).
#include <cstddef>
#include <cstdint>
#include <exception>

#include "io/recording.h"
#include "tests/fuzz/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = umbra::fuzz::WriteInput(data, size, "recording.yaml");
  try {
    (void)umbra::LoadRecordingYaml(path);
  } catch (const std::exception&) {
  }
  return 0;
}
