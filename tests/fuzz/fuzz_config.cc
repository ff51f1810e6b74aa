// libFuzzer target: the daemon configuration through umbra::LoadDaemonConfig
// (daemon/config.h), and its documented round trip: loading DescribeConfig's
// text again gives the same configuration (compared as text).
// Contract under test: any input either loads or throws a std::exception; a
// crash, sanitizer report, hang, abort or a round-trip mismatch is a finding.
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>

#include "daemon/config.h"
#include "tests/fuzz/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  umbra::fuzz::WriteSideFiles();
  // The state directory the loader falls back to: inside the harness's own directory, never a real one.
  setenv("STATE_DIRECTORY", (umbra::fuzz::InputDir() + "/state").c_str(), 1);
  const std::string path = umbra::fuzz::WriteInput(data, size, "umbrad.yaml");
  std::string described;
  try {
    described = umbra::DescribeConfig(umbra::LoadDaemonConfig(path));
  } catch (const std::exception&) {
    return 0;
  }
  // Over the input's own file: the text's header comment names the file it was loaded from.
  const std::string again_path = umbra::fuzz::WriteInput(reinterpret_cast<const std::uint8_t*>(described.data()),
                                                         described.size(), "umbrad.yaml");
  std::string again;
  try {
    again = umbra::DescribeConfig(umbra::LoadDaemonConfig(again_path));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "DescribeConfig's text does not load: %s\n---\n%s", e.what(), described.c_str());
    std::abort();
  }
  if (again != described) {
    std::fprintf(stderr, "DescribeConfig round trip differs:\n--- first\n%s--- again\n%s", described.c_str(),
                 again.c_str());
    std::abort();
  }
  return 0;
}
