// OpenEXR files in and out: env maps, HDRIs and linear float frames. This is
// the only place that includes OpenEXR headers (io/exr_io.cc); callers see a
// plain float image. All functions are thread-safe (no shared state) and
// report failures as std::runtime_error naming the file.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace umbra {

// A float image: an env map (equirect H x W, conventions.h), an HDRI or a
// linear frame. Row 0 is the top row (the zenith for env maps).
struct EnvImage {
  int height = 0;    // rows
  int width = 0;     // columns
  int channels = 0;  // 1 (luminance "Y") or 3 (linear R, G, B)
  // [height x width x channels], row-major, channels interleaved, linear.
  std::vector<float> data;
  // [height x width], row-major: 1 = texel is in the model, 0 = dropped.
  // Empty = every texel is kept.
  std::vector<std::uint8_t> mask;

  float& at(int row, int col, int channel) {
    return data[(static_cast<std::size_t>(row) * width + col) * channels + channel];
  }
  float at(int row, int col, int channel) const {
    return data[(static_cast<std::size_t>(row) * width + col) * channels + channel];
  }
  bool Kept(int row, int col) const {
    return mask.empty() || mask[static_cast<std::size_t>(row) * width + col] != 0;
  }
  // A zero-filled image without a mask.
  static EnvImage Zeros(int height, int width, int channels);
};

// Writes `image` as a float32 (FLOAT), ZIP-compressed scanline EXR: channel
// "Y" for one channel, "R","G","B" for three, plus a FLOAT "mask" channel
// (0/1) when image.mask is non-empty. Every attribute becomes a string header
// attribute "umbra.<key>" (callers pass conventions version, lambda_s,
// lambda_r, scene hash, kind, ...). The file is written to `path`.tmp and
// renamed, so `path` is either the old file or the complete new one. Throws
// std::runtime_error naming the path on a bad image or any I/O failure.
void WriteEnvExr(const std::string& path, const EnvImage& image,
                 const std::map<std::string, std::string>& attributes = {});

// Reads a scanline or tiled EXR (half, float or uint channels) into float:
// R,G,B if all three exist (3 channels), else Y, else the only colour channel
// (1 channel); alpha is ignored. A "mask" channel, if present, fills
// image.mask (value > 0.5 = kept). If `attributes` is given it receives the
// string attributes named "umbra.<key>", keyed by <key> (prefix removed).
// Throws std::runtime_error naming the file if it is missing, corrupt,
// truncated or has no usable channel.
EnvImage ReadExr(const std::string& path, std::map<std::string, std::string>* attributes = nullptr);

// The same from an EXR file held in memory (e.g. decoded from base64);
// `name_for_messages` names it in errors.
EnvImage ReadExrFromMemory(const char* data, std::size_t size, const std::string& name_for_messages,
                           std::map<std::string, std::string>* attributes = nullptr);

}  // namespace umbra
