#include "io/image_io.h"

#include <spdlog/sinks/stdout_color_sinks.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <system_error>
#include <type_traits>
#include <utility>

#include "estimator/conventions.h"
#include "io/atomic_file.h"
#include "io/image_codec.h"
#include "io/image_header.h"

namespace umbra {
namespace {

// ---------------------------------------------------------------- encodings

// IEC 61966-2-1 sRGB transfer curve and its exact inverse.
double SrgbToLinear(double e) { return e <= 0.04045 ? e / 12.92 : std::pow((e + 0.055) / 1.055, 2.4); }
double LinearToSrgb(double v) { return v <= 0.0031308 ? v * 12.92 : 1.055 * std::pow(v, 1.0 / 2.4) - 0.055; }

// Encoded -> linear; odd extension so that (noisy) negative encoded floats stay finite.
double Linearise(double e, Encoding encoding, double gamma) {
  const double magnitude = std::abs(e);
  double v = magnitude;
  switch (encoding) {
    case Encoding::kSrgb:
      v = SrgbToLinear(magnitude);
      break;
    case Encoding::kGamma:
      v = std::pow(magnitude, gamma);
      break;
    case Encoding::kLinear:
      break;
  }
  return e < 0 ? -v : v;
}

double Encode(double v, Encoding encoding, double gamma) {
  v = std::clamp(v, 0.0, 1.0);
  switch (encoding) {
    case Encoding::kSrgb:
      return LinearToSrgb(v);
    case Encoding::kGamma:
      return std::pow(v, 1.0 / gamma);
    case Encoding::kLinear:
      return v;
  }
  return v;
}

// Linearisation tables for integer frames (256 or 65536 entries), built once
// per (levels, encoding, gamma): the daemon prepares every frame with the same one.
std::shared_ptr<const std::vector<float>> LinearTable(int levels, Encoding encoding, double gamma) {
  struct Entry {
    int levels;
    Encoding encoding;
    double gamma;
    std::shared_ptr<const std::vector<float>> table;
  };
  static std::mutex mutex;
  static std::vector<Entry> cache;
  std::lock_guard<std::mutex> lock(mutex);
  for (const Entry& entry : cache)
    if (entry.levels == levels && entry.encoding == encoding && entry.gamma == gamma) return entry.table;
  auto table = std::make_shared<std::vector<float>>(levels);
  for (int i = 0; i < levels; ++i)
    (*table)[i] = static_cast<float>(Linearise(static_cast<double>(i) / (levels - 1), encoding, gamma));
  if (cache.size() >= 6) cache.erase(cache.begin());
  cache.push_back({levels, encoding, gamma, table});
  return table;
}

// ------------------------------------------------------------------- decode

// Full-resolution intermediates. They live in a per-thread workspace so that
// the daemon's frame loop does not allocate (and page-fault in) tens of MB
// per frame: cv::Mat::create reuses a buffer of the same size and type.
struct Workspace {
  cv::Mat linear;           // CV_32FC(1 or 3), RGB order, finite
  cv::Mat bad;              // CV_32FC1, 1 = unusable native pixel, else 0
  cv::Mat undistorted;      // remapped linear
  cv::Mat undistorted_bad;  // remapped bad, > 0 where a bad pixel or the outside contributes
};

struct Decoded {
  cv::Mat linear;  // header into Workspace::linear
  cv::Mat bad;     // header into Workspace::bad
  int saturated = 0;
  int invalid = 0;
};

// Smallest integer level k with k / max_value >= saturation (the test on encoded values).
double SaturationLevel(double saturation, double max_value) {
  double k = std::ceil(saturation * max_value);
  while (k > 0 && (k - 1) / max_value >= saturation) --k;
  while (k / max_value < saturation) ++k;
  return k;
}

// One encoded channel value -> linear value; flags saturated / non-finite.
// Integer types go through the table; floats are either linear or encoded.
template <typename T>
struct ChannelDecoder {
  const float* table = nullptr;  // integer types: levels -> linear
  double saturation_level = 0;   // integer: level, float: encoded value
  bool linear_float = false;
  Encoding encoding = Encoding::kLinear;
  double gamma = 1;

  float operator()(T raw, bool* saturated, bool* invalid) const {
    if constexpr (std::is_integral_v<T>) {
      *saturated |= raw >= saturation_level;
      return table[raw];
    } else {
      if (!std::isfinite(raw)) {
        *invalid = true;
        return 0.0f;
      }
      if (linear_float) return static_cast<float>(raw);
      *saturated |= raw >= saturation_level;
      return static_cast<float>(Linearise(raw, encoding, gamma));
    }
  }
};

// Pixel loop specialised on colour (3 colour channels or 1) and mono output:
// this runs on every native pixel of every frame.
template <typename T, bool kColour, bool kMono>
void DecodeRows(const cv::Mat& image, const std::array<int, 3>& colour_index, const ChannelDecoder<T>& decode,
                Decoded* out) {
  const int in_channels = image.channels();
  constexpr int kOutChannels = (kColour && !kMono) ? 3 : 1;
  const int ir = colour_index[0], ig = colour_index[1], ib = colour_index[2];
  for (int v = 0; v < image.rows; ++v) {
    const T* in = image.ptr<T>(v);
    float* lin = out->linear.ptr<float>(v);
    float* bad = out->bad.ptr<float>(v);
    int saturated_count = 0, invalid_count = 0;
    for (int u = 0; u < image.cols; ++u) {
      const T* px = in + static_cast<std::ptrdiff_t>(u) * in_channels;
      float* o = lin + static_cast<std::ptrdiff_t>(u) * kOutChannels;
      bool saturated = false, invalid = false;
      if constexpr (kColour) {
        float r = decode(px[ir], &saturated, &invalid);
        float g = decode(px[ig], &saturated, &invalid);
        float b = decode(px[ib], &saturated, &invalid);
        if (invalid) r = g = b = 0.0f;
        if constexpr (kMono) {
          o[0] = umbra::Luminance(r, g, b);
        } else {
          o[0] = r;
          o[1] = g;
          o[2] = b;
        }
      } else {
        o[0] = decode(px[0], &saturated, &invalid);
      }
      bad[u] = (saturated || invalid) ? 1.0f : 0.0f;
      saturated_count += saturated;
      invalid_count += invalid;
    }
    out->saturated += saturated_count;
    out->invalid += invalid_count;
  }
}

template <typename T>
void DecodeAs(const cv::Mat& image, const std::array<int, 3>& colour_index, bool colour, bool mono,
              const ChannelDecoder<T>& decode, Decoded* out) {
  if (!colour)
    DecodeRows<T, false, false>(image, colour_index, decode, out);
  else if (mono)
    DecodeRows<T, true, true>(image, colour_index, decode, out);
  else
    DecodeRows<T, true, false>(image, colour_index, decode, out);
}

Decoded Decode(const cv::Mat& image, bool rgb_order, bool is_linear_float, const InputOptions& input,
               const std::string& name, Workspace* workspace) {
  const int depth = image.depth();
  const int in_channels = image.channels();
  if (image.empty()) throw std::runtime_error(name + ": empty frame");
  if (in_channels < 1 || in_channels > 4)
    throw std::runtime_error(name + ": " + std::to_string(in_channels) + " channels (1 to 4 supported)");
  const bool integer = depth == CV_8U || depth == CV_16U;
  const bool floating = depth == CV_32F || depth == CV_64F;
  if (!integer && !floating)
    throw std::runtime_error(name + ": unsupported pixel depth (8U, 16U, 32F or 64F supported)");
  if (is_linear_float && !floating)
    throw std::runtime_error(name + ": linear input must be a float image (32F or 64F)");

  const bool colour = in_channels >= 3;
  std::array<int, 3> colour_index{0, 0, 0};
  if (colour) colour_index = rgb_order ? std::array<int, 3>{0, 1, 2} : std::array<int, 3>{2, 1, 0};
  const int out_channels = (colour && !input.mono) ? 3 : 1;

  workspace->linear.create(image.rows, image.cols, CV_32FC(out_channels));
  workspace->bad.create(image.rows, image.cols, CV_32FC1);
  Decoded out;
  out.linear = workspace->linear;
  out.bad = workspace->bad;
  std::shared_ptr<const std::vector<float>> table;
  if (integer) table = LinearTable(depth == CV_8U ? 256 : 65536, input.encoding, input.gamma);
  auto make = [&](auto tag) {
    using T = decltype(tag);
    ChannelDecoder<T> decode;
    decode.table = table ? table->data() : nullptr;
    decode.saturation_level = std::is_integral_v<T>
                                  ? SaturationLevel(input.saturation, std::numeric_limits<T>::max())
                                  : input.saturation;
    decode.linear_float = is_linear_float;
    decode.encoding = input.encoding;
    decode.gamma = input.gamma;
    DecodeAs<T>(image, colour_index, colour, input.mono, decode, &out);
  };
  switch (depth) {
    case CV_8U:
      make(std::uint8_t{});
      break;
    case CV_16U:
      make(std::uint16_t{});
      break;
    case CV_32F:
      make(float{});
      break;
    default:
      make(double{});
      break;
  }
  return out;
}

// --------------------------------------------------------------- undistort

bool HasDistortion(const CameraModel& camera) {
  return std::any_of(camera.distortion.begin(), camera.distortion.end(), [](double k) { return k != 0.0; });
}

struct UndistortMaps {
  cv::Mat map_x;  // CV_32FC1: source u for every undistorted pixel
  cv::Mat map_y;  // CV_32FC1: source v
};

// initUndistortRectifyMap is costly at video sizes and the camera rarely
// changes, so maps are kept for the last few (camera, size) pairs.
std::shared_ptr<const UndistortMaps> GetUndistortMaps(const CameraModel& camera) {
  std::vector<double> key = {static_cast<double>(camera.width),
                             static_cast<double>(camera.height),
                             camera.fx,
                             camera.fy,
                             camera.cx,
                             camera.cy};
  key.insert(key.end(), camera.distortion.begin(), camera.distortion.end());
  static std::mutex mutex;
  static std::vector<std::pair<std::vector<double>, std::shared_ptr<const UndistortMaps>>> cache;
  {
    std::lock_guard<std::mutex> lock(mutex);
    for (const auto& [k, maps] : cache)
      if (k == key) return maps;
  }
  const cv::Matx33d camera_matrix(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  const cv::Mat distortion(camera.distortion, true);
  auto maps = std::make_shared<UndistortMaps>();
  cv::initUndistortRectifyMap(camera_matrix, distortion.reshape(1, 1), cv::noArray(), camera_matrix,
                              cv::Size(camera.width, camera.height), CV_32FC1, maps->map_x, maps->map_y);
  std::lock_guard<std::mutex> lock(mutex);
  if (cache.size() >= 4) cache.erase(cache.begin());
  cache.emplace_back(std::move(key), maps);
  return maps;
}

// ------------------------------------------------------------------ frames

ModelFrame Prepare(const cv::Mat& image, bool rgb_order, bool is_linear_float, const cv::Mat& file_mask,
                   const CameraModel& camera_native, const InputOptions& input, int model_width,
                   int model_height, const std::string& name) {
  if (model_width <= 0 || model_height <= 0)
    throw std::runtime_error(name + ": model size " + std::to_string(model_width) + "x" +
                             std::to_string(model_height) + " must be positive");
  if (camera_native.width <= 0 || camera_native.height <= 0)
    throw std::runtime_error(name + ": the camera has no native size");
  if (image.empty()) throw std::runtime_error(name + ": empty frame");
  // Checked before any pixel work: a wrong-size frame is a configuration error.
  const int width = image.cols, height = image.rows;
  CameraModel camera = camera_native;
  if (width != camera_native.width || height != camera_native.height) {
    const double frame_aspect = static_cast<double>(width) / height;
    const double camera_aspect = static_cast<double>(camera_native.width) / camera_native.height;
    if (std::abs(frame_aspect / camera_aspect - 1.0) > 0.005) {
      char aspects[64];
      std::snprintf(aspects, sizeof(aspects), "%.4f vs %.4f", frame_aspect, camera_aspect);
      throw std::runtime_error(name + ": frame is " + std::to_string(width) + "x" + std::to_string(height) +
                               " but the camera is " + std::to_string(camera_native.width) + "x" +
                               std::to_string(camera_native.height) + " (aspect " + aspects + ")");
    }
    // Distortion coefficients act on normalised coordinates: they survive rescaling.
    camera = camera_native.Rescaled(width, height);
    camera.distortion = camera_native.distortion;
  }

  thread_local Workspace workspace;
  Decoded decoded = Decode(image, rgb_order, is_linear_float, input, name, &workspace);
  if (!file_mask.empty()) {
    for (int v = 0; v < image.rows; ++v) {
      const std::uint8_t* keep = file_mask.ptr<std::uint8_t>(v);
      float* bad = decoded.bad.ptr<float>(v);
      for (int u = 0; u < image.cols; ++u)
        if (!keep[u] && bad[u] == 0.0f) {
          bad[u] = 1.0f;
          ++decoded.invalid;
        }
    }
  }

  cv::Mat linear = decoded.linear;
  cv::Mat bad = decoded.bad;
  if (HasDistortion(camera)) {
    std::shared_ptr<const UndistortMaps> maps;
    try {
      maps = GetUndistortMaps(camera);
    } catch (const cv::Exception& e) {
      throw std::runtime_error(name + ": cannot build the undistortion map for the camera: " + e.what());
    }
    cv::remap(linear, workspace.undistorted, maps->map_x, maps->map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT,
              cv::Scalar::all(0));
    // Outside the frame counts as bad, so edge pixels without full support are dropped.
    cv::remap(bad, workspace.undistorted_bad, maps->map_x, maps->map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT,
              cv::Scalar::all(1));
    linear = workspace.undistorted;
    bad = workspace.undistorted_bad;
  }
  if (width != model_width || height != model_height) {
    cv::Mat resized, resized_bad;
    cv::resize(linear, resized, cv::Size(model_width, model_height), 0, 0, cv::INTER_AREA);
    cv::resize(bad, resized_bad, cv::Size(model_width, model_height), 0, 0, cv::INTER_AREA);
    linear = resized;
    bad = resized_bad;
  }

  ModelFrame frame;
  frame.width = model_width;
  frame.height = model_height;
  frame.channels = linear.channels();
  frame.source = name;
  frame.native_width = width;
  frame.native_height = height;
  frame.saturated_native = decoded.saturated;
  frame.invalid_native = decoded.invalid;
  frame.values.resize(static_cast<Eigen::Index>(model_width) * model_height, frame.channels);
  frame.valid.assign(static_cast<std::size_t>(model_width) * model_height, 1);
  for (int v = 0; v < model_height; ++v) {
    const float* row = linear.ptr<float>(v);
    const float* bad_row = bad.ptr<float>(v);
    for (int u = 0; u < model_width; ++u) {
      const Eigen::Index p = static_cast<Eigen::Index>(v) * model_width + u;
      for (int c = 0; c < frame.channels; ++c) frame.values(p, c) = row[u * frame.channels + c];
      if (bad_row[u] > 0.0f) {
        frame.valid[p] = 0;
        ++frame.invalid_model;
      }
    }
  }
  IoLogger()->debug("{}: {}x{} -> {}x{}, {} saturated and {} invalid native pixels, {} invalid model pixels",
                    name, width, height, model_width, model_height, frame.saturated_native,
                    frame.invalid_native, frame.invalid_model);
  return frame;
}

std::string Lowercase(std::string text) {
  for (char& c : text) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return text;
}

// --------------------------------------------------------------- previews

void WritePngAtomically(const std::string& path, const cv::Mat& image) {
  const std::vector<std::uint8_t> bytes = EncodePng(image, path);
  WriteFileAtomically(path, bytes.data(), bytes.size());
}

float Luminance(const EnvImage& image, std::size_t pixel) {
  const float* px = image.data.data() + pixel * image.channels;
  const float value = image.channels >= 3 ? umbra::Luminance(px[0], px[1], px[2]) : px[0];
  return std::isfinite(value) ? value : 0.0f;
}

// 99th percentile of the given values (0 if none).
float Percentile99(std::vector<float> values) {
  if (values.empty()) return 0.0f;
  const std::size_t k = static_cast<std::size_t>(0.99 * static_cast<double>(values.size() - 1));
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(k), values.end());
  return values[k];
}

// RdBu-like diverging map in sRGB, t in [-1, 1]: blue, light grey at 0, red.
cv::Vec3b Diverging(float t) {
  static constexpr std::array<std::array<float, 3>, 5> kStops = {
      {{33, 102, 172}, {146, 197, 222}, {240, 240, 240}, {244, 165, 130}, {178, 24, 43}}};
  const float x = (std::clamp(t, -1.0f, 1.0f) + 1.0f) * 2.0f;  // 0 .. 4
  const int i = std::min(3, static_cast<int>(x));
  const float f = x - i;
  cv::Vec3b bgr;
  for (int c = 0; c < 3; ++c)
    bgr[2 - c] = cv::saturate_cast<uchar>(kStops[i][c] + f * (kStops[i + 1][c] - kStops[i][c]));
  return bgr;
}

cv::Mat RenderPreview(const EnvImage& image, PreviewKind kind, int scale, const std::string& path) {
  if (image.width <= 0 || image.height <= 0 || (image.channels != 1 && image.channels != 3) ||
      image.data.size() != static_cast<std::size_t>(image.width) * image.height * image.channels ||
      (!image.mask.empty() && image.mask.size() != static_cast<std::size_t>(image.width) * image.height))
    throw std::runtime_error("cannot write preview '" + path + "': malformed image");
  if (scale < 1 || scale > 256) throw std::runtime_error("cannot write preview '" + path + "': bad scale");
  const std::size_t pixels = static_cast<std::size_t>(image.width) * image.height;
  std::vector<float> kept;
  kept.reserve(pixels);
  float max_value = 0.0f;
  for (std::size_t p = 0; p < pixels; ++p) {
    if (!image.mask.empty() && !image.mask[p]) continue;
    const float l = Luminance(image, p);
    const float key = kind == PreviewKind::kDifferential ? std::abs(l) : l;
    kept.push_back(key);
    max_value = std::max(max_value, key);
  }
  float level = Percentile99(std::move(kept));
  if (!(level > 0.0f)) level = max_value;
  if (!(level > 0.0f)) level = 1.0f;

  // Colour of every image pixel at native size, BGR.
  cv::Mat small(image.height, image.width, CV_8UC3);
  for (int r = 0; r < image.height; ++r) {
    for (int c = 0; c < image.width; ++c) {
      const std::size_t p = static_cast<std::size_t>(r) * image.width + c;
      cv::Vec3b& out = small.at<cv::Vec3b>(r, c);
      if (kind == PreviewKind::kDifferential) {
        out = Diverging(Luminance(image, p) / level);
        continue;
      }
      const float exposure = 0.9f / level;
      for (int k = 0; k < 3; ++k) {
        const float value = image.channels == 3 ? image.data[p * 3 + k] : image.data[p];
        const double linear = std::isfinite(value) ? value * exposure : 0.0;
        out[2 - k] = cv::saturate_cast<uchar>(std::round(255.0 * Encode(linear, Encoding::kSrgb, 1.0)));
      }
    }
  }
  cv::Mat big;
  cv::resize(small, big, cv::Size(image.width * scale, image.height * scale), 0, 0, cv::INTER_NEAREST);
  if (!image.mask.empty()) {
    const bool hatch = scale >= 4;
    for (int y = 0; y < big.rows; ++y) {
      for (int x = 0; x < big.cols; ++x) {
        if (image.mask[static_cast<std::size_t>(y / scale) * image.width + x / scale]) continue;
        const uchar grey = hatch && (x + y) % 4 == 0 ? 112 : 64;
        big.at<cv::Vec3b>(y, x) = cv::Vec3b(grey, grey, grey);
      }
    }
  }
  return big;
}

EnvImage FromModelValues(const Eigen::Ref<const Eigen::MatrixXf>& values, int width, int height,
                         const std::vector<std::uint8_t>& valid, const std::string& path) {
  if (width <= 0 || height <= 0 || values.rows() != static_cast<Eigen::Index>(width) * height ||
      (values.cols() != 1 && values.cols() != 3) ||
      (!valid.empty() && valid.size() != static_cast<std::size_t>(width) * height))
    throw std::runtime_error("cannot write '" + path + "': values are " + std::to_string(values.rows()) +
                             "x" + std::to_string(values.cols()) + ", expected " +
                             std::to_string(width * height) +
                             " pixels x 1 or 3 channels (and a matching valid mask)");
  EnvImage image = EnvImage::Zeros(height, width, static_cast<int>(values.cols()));
  for (Eigen::Index p = 0; p < values.rows(); ++p)
    for (Eigen::Index c = 0; c < values.cols(); ++c) image.data[p * values.cols() + c] = values(p, c);
  image.mask = valid;
  return image;
}

// Exact overlap of [lo0, hi0] and [lo1, hi1] in cos(theta): cos(lo) - cos(hi)
// written without cancellation near the poles.
double CosBand(double lo, double hi) { return 2.0 * std::sin(0.5 * (lo + hi)) * std::sin(0.5 * (hi - lo)); }

}  // namespace

std::shared_ptr<spdlog::logger> IoLogger() {
  static std::mutex mutex;
  std::lock_guard<std::mutex> lock(mutex);
  std::shared_ptr<spdlog::logger> logger = spdlog::get("io");
  if (!logger) logger = spdlog::stderr_color_mt("io");
  return logger;
}

ModelFrame LoadModelFrame(const std::string& path, const CameraModel& camera_native,
                          const InputOptions& input, int model_width, int model_height) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw std::runtime_error("cannot read frame '" + path + "': no such file");
  const std::string extension = Lowercase(std::filesystem::path(path).extension().string());
  if (extension == ".exr") {
    CheckImageHeaderSize(path, "frame");  // before decoding: a small file may decode to gigabytes
    const EnvImage exr = ReadExr(path);
    cv::Mat image(exr.height, exr.width, CV_32FC(exr.channels), const_cast<float*>(exr.data.data()));
    cv::Mat mask;
    if (!exr.mask.empty())
      mask = cv::Mat(exr.height, exr.width, CV_8UC1, const_cast<std::uint8_t*>(exr.mask.data()));
    return Prepare(image, /*rgb_order=*/true, /*is_linear_float=*/true, mask, camera_native, input,
                   model_width, model_height, path);
  }
  cv::Mat image;
  try {
    image = DecodeImageFile(path, ImageColour::kUnchanged, "frame");  // checks the header's size first
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(std::string("cannot read frame: ") + e.what());
  }
  return Prepare(image, /*rgb_order=*/false, /*is_linear_float=*/false, cv::Mat(), camera_native, input,
                 model_width, model_height, path);
}

ModelFrame PrepareModelFrame(const cv::Mat& image, bool is_linear_float, const CameraModel& camera_native,
                             const InputOptions& input, int model_width, int model_height,
                             const std::string& name) {
  return Prepare(image, /*rgb_order=*/false, is_linear_float, cv::Mat(), camera_native, input, model_width,
                 model_height, name);
}

void WriteEnvPreviewPng(const std::string& path, const EnvImage& image, PreviewKind kind, int scale) {
  WritePngAtomically(path, RenderPreview(image, kind, scale, path));
}

void WriteModelImagePng(const std::string& path, const Eigen::Ref<const Eigen::MatrixXf>& values, int width,
                        int height, const std::vector<std::uint8_t>& valid, PreviewKind kind, int scale) {
  WritePngAtomically(path,
                     RenderPreview(FromModelValues(values, width, height, valid, path), kind, scale, path));
}

void WriteFramePng16(const std::string& path, const Eigen::Ref<const Eigen::MatrixXf>& linear_values,
                     int width, int height, int channels, Encoding encoding, double gamma) {
  if (channels != 1 && channels != 3)
    throw std::runtime_error("cannot write '" + path + "': " + std::to_string(channels) + " channels");
  if (linear_values.cols() != channels)
    throw std::runtime_error("cannot write '" + path + "': values have " +
                             std::to_string(linear_values.cols()) + " columns, expected " +
                             std::to_string(channels));
  if (encoding == Encoding::kGamma && !(gamma > 0))
    throw std::runtime_error("cannot write '" + path + "': gamma must be positive");
  const EnvImage image = FromModelValues(linear_values, width, height, {}, path);
  cv::Mat png(height, width, CV_16UC(channels));
  for (int v = 0; v < height; ++v) {
    std::uint16_t* row = png.ptr<std::uint16_t>(v);
    for (int u = 0; u < width; ++u) {
      for (int c = 0; c < channels; ++c) {
        const float value = image.at(v, u, c);
        const double e = Encode(std::isfinite(value) ? value : 0.0, encoding, gamma);
        // OpenCV stores colour as BGR.
        row[u * channels + (channels == 3 ? 2 - c : 0)] =
            static_cast<std::uint16_t>(std::lround(e * 65535.0));
      }
    }
  }
  WritePngAtomically(path, png);
}

void WriteFrameExr(const std::string& path, const Eigen::Ref<const Eigen::MatrixXf>& linear_values, int width,
                   int height, int channels, const std::vector<std::uint8_t>& valid,
                   const std::map<std::string, std::string>& attributes) {
  if (linear_values.cols() != channels)
    throw std::runtime_error("cannot write '" + path + "': values have " +
                             std::to_string(linear_values.cols()) + " columns, expected " +
                             std::to_string(channels));
  WriteEnvExr(path, FromModelValues(linear_values, width, height, valid, path), attributes);
}

EnvImage ResampleEquirect(const EnvImage& source, int env_height, int env_width, double rotation_deg,
                          HdriStats* stats) {
  if (source.width <= 0 || source.height <= 0 || source.channels < 1 ||
      source.data.size() != static_cast<std::size_t>(source.width) * source.height * source.channels)
    throw std::runtime_error("ResampleEquirect: malformed source image");
  if (env_height <= 0 || env_width <= 0)
    throw std::runtime_error("ResampleEquirect: target grid must be positive");
  if (!std::isfinite(rotation_deg)) throw std::runtime_error("ResampleEquirect: rotation must be finite");
  HdriStats local;
  HdriStats& s = stats ? *stats : local;
  s = HdriStats();
  bool any_finite = false;

  // Azimuth overlaps of every source column with target columns (in radians),
  // with the column rotated by rotation_deg and wrapped around.
  struct Overlap {
    int index;
    double weight;
  };
  const double column_width = static_cast<double>(env_width) / source.width;  // in target columns
  double shift = std::fmod(rotation_deg / 360.0 * env_width, static_cast<double>(env_width));
  if (shift < 0) shift += env_width;
  std::vector<std::vector<Overlap>> column_overlaps(source.width);
  for (int x = 0; x < source.width; ++x) {
    const double u0 = x * column_width + shift, u1 = u0 + column_width;
    for (long k = static_cast<long>(std::floor(u0)); k < u1; ++k) {
      const double overlap = std::min(u1, k + 1.0) - std::max(u0, static_cast<double>(k));
      if (overlap <= 0) continue;
      column_overlaps[x].push_back(
          {static_cast<int>(((k % env_width) + env_width) % env_width), overlap * 2.0 * kPi / env_width});
    }
  }
  // Polar overlaps of every source row with target rows, as cos-theta bands.
  std::vector<std::vector<Overlap>> row_overlaps(source.height);
  for (int y = 0; y < source.height; ++y) {
    const double t0 = kPi * y / source.height, t1 = kPi * (y + 1) / source.height;
    const int first =
        std::max(0, static_cast<int>(std::floor(static_cast<double>(y) * env_height / source.height)) - 1);
    const int last = std::min(
        env_height - 1, static_cast<int>(std::ceil(static_cast<double>(y + 1) * env_height / source.height)));
    for (int i = first; i <= last; ++i) {
      const double lo = std::max(t0, kPi * i / env_height), hi = std::min(t1, kPi * (i + 1) / env_height);
      if (hi > lo) row_overlaps[y].push_back({i, CosBand(lo, hi)});
    }
  }

  std::vector<double> sum(static_cast<std::size_t>(env_height) * env_width * 3, 0.0);
  const int colour = source.channels >= 3 ? 3 : 1;
  for (int y = 0; y < source.height; ++y) {
    for (int x = 0; x < source.width; ++x) {
      std::array<double, 3> value{0, 0, 0};
      for (int c = 0; c < colour; ++c) {
        const float raw = source.at(y, x, c);
        if (!std::isfinite(raw)) {
          ++s.non_finite;
          continue;
        }
        if (!any_finite || raw < s.min_value) s.min_value = raw;
        any_finite = true;
        if (raw < 0) {
          ++s.negatives;
          continue;
        }
        value[c] = raw;
      }
      if (colour == 1) value = {value[0], value[0], value[0]};
      for (const Overlap& row : row_overlaps[y]) {
        for (const Overlap& col : column_overlaps[x]) {
          const double w = row.weight * col.weight;
          double* out = sum.data() + (static_cast<std::size_t>(row.index) * env_width + col.index) * 3;
          out[0] += w * value[0];
          out[1] += w * value[1];
          out[2] += w * value[2];
        }
      }
    }
  }
  EnvImage env = EnvImage::Zeros(env_height, env_width, 3);
  for (int i = 0; i < env_height; ++i) {
    const double solid_angle =
        2.0 * kPi / env_width * CosBand(kPi * i / env_height, kPi * (i + 1) / env_height);
    for (int j = 0; j < env_width; ++j)
      for (int c = 0; c < 3; ++c)
        env.at(i, j, c) =
            static_cast<float>(sum[(static_cast<std::size_t>(i) * env_width + j) * 3 + c] / solid_angle);
  }
  return env;
}

EnvImage LoadHdriAsEnv(const std::string& exr_path, int env_height, int env_width, double rotation_deg,
                       HdriStats* stats) {
  HdriStats local;
  HdriStats& s = stats ? *stats : local;
  EnvImage env = ResampleEquirect(ReadExr(exr_path), env_height, env_width, rotation_deg, &s);
  if (s.negatives > 0 || s.non_finite > 0)
    IoLogger()->info("{}: clamped {} negative values (min {}) and {} non-finite values to 0", exr_path,
                     s.negatives, s.min_value, s.non_finite);
  return env;
}

}  // namespace umbra
