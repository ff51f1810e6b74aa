// The image files umbra reads and writes, decoded and encoded in process
// with libpng and libjpeg-turbo: PNG (1-16 bit, grey, grey + alpha, RGB,
// RGBA, palette) and baseline or progressive JPEG (grey, YCbCr). The other
// formats umbra accepts (PNM, BMP, TIFF) and every video go through OpenCV's
// imgcodecs and videoio, which are loaded only when such a file comes
// (io/cv_plugin.h): linking them pulls in about 230 shared libraries (GDAL,
// Poppler, FFmpeg, GStreamer, ...) that cost every umbra and umbrad process
// about 0.16 s of start-up and 57 MB of resident memory whether it reads one
// PNG or none (docs/THROUGHPUT.md).
//
// The results are what cv::imread gives for the same file, channel order
// (BGR, BGRA) included, so that either path feeds the rest of umbra the same
// matrix; tests/io/image_codec_test.cc checks that against OpenCV.
// Thread-safe (no shared state).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace umbra {

enum class ImageColour {
  kUnchanged,  // cv::IMREAD_UNCHANGED: as stored (grey stays 1 channel, alpha kept, 16 bit kept)
  kBgr,        // cv::IMREAD_COLOR: 8-bit BGR
};

// Decodes the file; throws std::runtime_error naming `path` when it cannot
// be read or decoded. The header's size is checked first
// (CheckImageHeaderSize, io/image_header.h): `what` names the file's role in
// that message ("frame", "texture").
cv::Mat DecodeImageFile(const std::string& path, ImageColour colour = ImageColour::kUnchanged,
                        const std::string& what = "image");
// The same for bytes in memory (an MJPEG frame); `name` in messages.
cv::Mat DecodeImageBytes(const std::uint8_t* data, std::size_t size, ImageColour colour, const std::string& name);

// PNG bytes of an 8- or 16-bit image of 1, 3 (BGR) or 4 (BGRA) channels, as
// cv::imencode(".png") writes them (zlib level 1). Throws
// std::runtime_error naming `name` for another type or an empty image.
std::vector<std::uint8_t> EncodePng(const cv::Mat& image, const std::string& name);

// Which decoder a file's first bytes select (PNG and JPEG here, anything
// else the OpenCV plugin).
bool IsPngSignature(const std::uint8_t* data, std::size_t size);
bool IsJpegSignature(const std::uint8_t* data, std::size_t size);

}  // namespace umbra
