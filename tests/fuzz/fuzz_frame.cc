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
#include "io/image_header.h"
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

// The harness's own size bound, tighter than production's: 256 px a side.
// The production reader refuses more than limits::kMaxImageSidePx (16384) a
// side from the header before decoding, but every square frame below that is
// decoded, linearised, undistorted and area-averaged in full, which under
// ASan takes seconds for a few Mpixel: with the 16 Mpixel cap the target ran
// at 3 exec/s. At 256 x 256 every code path is still reached (the camera is
// 64 x 64, so a larger square frame still takes the rescaling path); what is
// given up is only the cost of large frames, not a parser branch.
constexpr long long kHarnessMaxSide = 256;

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  // A second bound behind the header check (every accepted format's size,
  // TIFF's from its first IFD, is read before decoding; CheckImageHeaderSize
  // refuses DICOM, WebP, JPEG 2000... by their magic): OpenCV's own pixel
  // cap, read once at the first decode, set to the same 256 x 256, for a
  // file whose later parts (a TIFF's tiles, say) claim more than its header.
  setenv("OPENCV_IO_MAX_IMAGE_PIXELS", "65536", 0);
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
    // Same header check as LoadModelFrame's, with the harness bound (throws past it).
    umbra::CheckImageHeaderSize(path, "frame", kHarnessMaxSide);
    (void)umbra::LoadModelFrame(path, camera, input, 16, 16);
  } catch (const std::exception&) {
  }
  return 0;
}
