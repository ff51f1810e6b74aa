// libFuzzer target: frame decoding through the io frame reader
// umbra::LoadModelFrame (io/image_io.h): PNG, PGM/PPM (any format OpenCV
// detects from the content) or EXR bytes, chosen by the input's magic, into a
// 64x64 distorted camera at a 16x16 model (decode, saturation test,
// linearise, undistort, area-average).
// Contract under test: any input either loads or throws a std::exception; a
// crash, sanitizer report, hang or abort is a finding.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <string>

#include "estimator/scene.h"
#include "io/image_io.h"
#include "tests/fuzz/fuzz_input.h"

namespace {

umbra::CameraModel Camera() {
  umbra::CameraModel camera;
  camera.width = camera.height = 64;
  camera.fx = camera.fy = 80;
  camera.cx = camera.cy = 31.5;
  camera.distortion = {0.1, -0.05, 0.001, -0.002, 0.007};
  return camera;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  // Known, separately handled bug: a header claiming a huge image makes the
  // decoder allocate gigabytes (libFuzzer's rss limit stops the run). OpenCV's
  // own cap, lowered to 16 Mpixel, turns that into a read error here.
  setenv("OPENCV_IO_MAX_IMAGE_PIXELS", "16777216", 0);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const umbra::CameraModel camera = Camera();
  // The reader dispatches on the extension: EXR (magic 76 2f 31 01) goes to OpenEXR, the rest to OpenCV.
  static const std::uint8_t kExrMagic[4] = {0x76, 0x2f, 0x31, 0x01};
  const bool exr = size >= 4 && std::memcmp(data, kExrMagic, 4) == 0;
  const std::string path = umbra::fuzz::WriteInput(data, size, exr ? "frame.exr" : "frame.png");
  umbra::InputOptions input;
  // The last byte picks the input options, so that every decoding path is reached from one corpus.
  if (size > 0) {
    input.encoding = static_cast<umbra::Encoding>(data[size - 1] % 3);
    input.mono = (data[size - 1] & 4) != 0;
  }
  try {
    (void)umbra::LoadModelFrame(path, camera, input, 16, 16);
  } catch (const std::exception&) {
  }
  return 0;
}
