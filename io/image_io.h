// Images in and out with OpenCV: camera frames turned into linear model
// images (linearise, drop saturated pixels, undistort, area-average), HDRIs
// resampled onto the env grid, and PNG previews of env maps and model images.
// Conventions: estimator/conventions.h. All functions are thread-safe; errors
// are std::runtime_error carrying the file or frame name.
#pragma once

#include <spdlog/spdlog.h>

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "estimator/scene.h"
#include "io/exr_io.h"

namespace umbra {

// The io module's named logger "io" (created on stderr if the executable has
// not registered one).
std::shared_ptr<spdlog::logger> IoLogger();

// A camera frame at model resolution, ready for the solve.
struct ModelFrame {
  int width = 0;     // model image width, pixels
  int height = 0;    // model image height, pixels
  int channels = 0;  // 1 (mono / grey input) or 3 (linear R, G, B)
  // [width*height x channels], linear image values; row index = v * width + u.
  // Finite everywhere (bad native pixels are zeroed before averaging); the
  // values of invalid pixels are meaningless.
  Eigen::MatrixXf values;
  // [width*height]: 1 = usable, 0 = a saturated, non-finite, masked-out or
  // outside-the-undistorted-frame native pixel lies in the footprint.
  std::vector<std::uint8_t> valid;
  int saturated_native = 0;  // native pixels with any channel >= input.saturation
  int invalid_native = 0;    // native pixels that are non-finite (float input) or masked in the file
  int invalid_model = 0;     // model pixels with valid == 0
  std::string source;        // file path or frame name, for messages
  int native_width = 0;      // the frame as given (before rescaling to the model), pixels
  int native_height = 0;
};

// Reads a frame file and prepares it for the model: PNG/JPEG/TIFF (8 or 16
// bit, grey, BGR or BGRA; alpha ignored) decoded with the encoding of `input`,
// or .exr (linear float: no saturation test, encoding ignored; a "mask"
// channel marks pixels to drop). See PrepareModelFrame for the steps.
// Throws std::runtime_error naming the file if it cannot be read, and
// "PATH: frame is WxH but the camera is WcxHc (aspect a vs b)" if its aspect
// ratio differs from the camera's by more than 0.5%.
ModelFrame LoadModelFrame(const std::string& path, const CameraModel& camera_native,
                          const InputOptions& input, int model_width, int model_height);

// The same from memory (the daemon's capture path). `image`: 1, 3 (BGR, as
// OpenCV delivers) or 4 (BGRA) channels. Integer depths (8U, 16U) are encoded
// values normalised by the type's maximum; float depths (32F, 64F) are
// linear when `is_linear_float` (no saturation test, non-finite = invalid),
// else encoded values in [0, 1]. Steps: saturation test on encoded values ->
// linearise (sRGB exact inverse, v^gamma, or identity) -> Rec.709 luminance
// if input.mono and the image has colour -> accept a frame of another size
// but the camera's aspect ratio (the camera is rescaled) -> undistort to the
// same K if the camera has distortion (bilinear; a model pixel is invalid if
// a bad pixel or the outside of the frame contributes) -> area-average to
// model_width x model_height. Throws std::runtime_error on an unsupported
// depth/channel count or the aspect mismatch above (message prefix `name`).
// Thread-safe; each calling thread keeps its full-resolution scratch buffers
// (about 8 floats per native pixel) for reuse, and undistortion maps are
// cached for the last few (camera, size) pairs.
ModelFrame PrepareModelFrame(const cv::Mat& image, bool is_linear_float, const CameraModel& camera_native,
                             const InputOptions& input, int model_width, int model_height,
                             const std::string& name);

enum class PreviewKind {
  kAbsolute,      // exposure: 99th percentile of luminance -> 0.9, sRGB encoded
  kDifferential,  // diverging map on luminance: blue < 0 < red, light grey at 0
};

// Env map preview, 8-bit RGB PNG of (height*scale) x (width*scale), nearest
// neighbour upscaling. Absolute: colour (or grey) with the exposure above.
// Differential: symmetric scale = 99th percentile of |luminance| over kept
// texels (max if that is 0). Dropped texels (mask 0) are drawn dark grey,
// hatched when scale >= 4. Written atomically (PATH.tmp + rename).
void WriteEnvPreviewPng(const std::string& path, const EnvImage& image, PreviewKind kind, int scale = 8);

// The same for a model-resolution image: values [width*height x channels]
// (1 or 3 channels), valid [width*height] or empty (all valid).
void WriteModelImagePng(const std::string& path, const Eigen::Ref<const Eigen::MatrixXf>& values, int width,
                        int height, const std::vector<std::uint8_t>& valid, PreviewKind kind, int scale = 1);

// Encodes linear values (clipped to [0, 1]) with `encoding` (sRGB, 1/gamma
// power, or identity) into a 16-bit grey or RGB PNG that LoadModelFrame reads
// back. linear_values: [width*height x channels], channels 1 or 3. Atomic.
void WriteFramePng16(const std::string& path, const Eigen::Ref<const Eigen::MatrixXf>& linear_values,
                     int width, int height, int channels, Encoding encoding, double gamma = 2.2);

// Writes linear values as a float32 EXR frame (exr_io), read back exactly by
// LoadModelFrame. `valid`, if non-empty, becomes the file's mask channel.
void WriteFrameExr(const std::string& path, const Eigen::Ref<const Eigen::MatrixXf>& linear_values, int width,
                   int height, int channels, const std::vector<std::uint8_t>& valid = {},
                   const std::map<std::string, std::string>& attributes = {});

struct HdriStats {
  long negatives = 0;      // channel values < 0 in the source, clamped to 0
  long non_finite = 0;     // NaN/Inf channel values in the source, set to 0
  float min_value = 0.0f;  // smallest finite source value (before clamping)
};

// Resamples an equirect image in our convention (top row = zenith, column x
// spans azimuth [2pi x/W, 2pi (x+1)/W], centre phi = 2pi (x+0.5)/W from +X
// towards +Y) onto an env_height x env_width grid, RGB out (grey sources are
// replicated). Negative and non-finite values become 0 (counted in `stats`).
// The environment is rotated about +Z by rotation_deg (a direction at phi
// moves to phi + rotation). Each target texel is the solid-angle weighted
// average of the source pixels it overlaps, with exact overlaps (any ratio),
// so total power sum(value * solid angle) is preserved.
EnvImage ResampleEquirect(const EnvImage& source, int env_height, int env_width, double rotation_deg = 0.0,
                          HdriStats* stats = nullptr);

// ReadExr + ResampleEquirect.
EnvImage LoadHdriAsEnv(const std::string& exr_path, int env_height, int env_width, double rotation_deg = 0.0,
                       HdriStats* stats = nullptr);

}  // namespace umbra
