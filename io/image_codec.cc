#include "io/image_codec.h"

// libpng and libjpeg report errors by longjmp. Each decoder keeps everything
// that must survive one (the matrix, the row pointers, the message) in a
// struct reached through a pointer set before setjmp, and no C++ object is
// created between setjmp and a libpng or libjpeg call that may jump.
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <memory>
#include <stdexcept>

#include <jpeglib.h>
#include <png.h>

#include <opencv2/imgcodecs.hpp>  // the IMREAD_* flags only (no library: io/cv_plugin.h)

#include "estimator/limits.h"
#include "io/cv_plugin.h"
#include "io/image_header.h"

namespace umbra {
namespace {

// ------------------------------------------------------------------ PNG

struct PngState {
  const std::uint8_t* data = nullptr;
  std::size_t size = 0, offset = 0;
  char message[320] = {0};
  char warning[160] = {0};  // the last warning: libpng explains some errors only there
  cv::Mat image;
  std::vector<png_bytep> rows;
  std::vector<std::uint8_t>* out = nullptr;
};

void PngError(png_structp png, png_const_charp message) {
  auto* s = static_cast<PngState*>(png_get_error_ptr(png));
  if (s->warning[0])  // e.g. "Invalid IHDR data" after "Image width exceeds user limit in IHDR"
    std::snprintf(s->message, sizeof s->message, "%s (%s)", message ? message : "libpng error", s->warning);
  else
    std::snprintf(s->message, sizeof s->message, "%s", message ? message : "libpng error");
  png_longjmp(png, 1);
}

// Kept for an error that follows; never printed (e.g. "iCCP: known incorrect
// sRGB profile" is not ours to report).
void PngWarning(png_structp png, png_const_charp message) {
  auto* s = static_cast<PngState*>(png_get_error_ptr(png));
  std::snprintf(s->warning, sizeof s->warning, "%s", message ? message : "");
}

void PngRead(png_structp png, png_bytep out, png_size_t length) {
  auto* s = static_cast<PngState*>(png_get_io_ptr(png));
  if (length > s->size - s->offset) png_error(png, "the file ends early (truncated PNG)");
  std::memcpy(out, s->data + s->offset, length);
  s->offset += length;
}

void PngWrite(png_structp png, png_bytep data, png_size_t length) {
  auto* s = static_cast<PngState*>(png_get_io_ptr(png));
  s->out->insert(s->out->end(), data, data + length);
}

void PngFlush(png_structp) {}

// The type cv::imread gives (OpenCV's PNG decoder): RGB and palette images
// with a tRNS chunk and every image with an alpha channel get 4 channels,
// grey 1 (a grey tRNS is dropped), the rest 3; 16 bits stay 16 bits.
int PngUnchangedType(int colour_type, int bit_depth, bool has_trns) {
  int channels = 1;
  if (colour_type == PNG_COLOR_TYPE_RGB || colour_type == PNG_COLOR_TYPE_PALETTE)
    channels = has_trns ? 4 : 3;
  else if (colour_type == PNG_COLOR_TYPE_GRAY_ALPHA || colour_type == PNG_COLOR_TYPE_RGB_ALPHA)
    channels = 4;
  return CV_MAKETYPE(bit_depth == 16 ? CV_16U : CV_8U, channels);
}

// False with s->message set on a libpng error.
bool DecodePngInto(PngState* s, ImageColour colour) {
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, s, PngError, PngWarning);
  if (!png) {
    std::snprintf(s->message, sizeof s->message, "out of memory");
    return false;
  }
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    std::snprintf(s->message, sizeof s->message, "out of memory");
    return false;
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  png_set_user_limits(png, limits::kMaxImageSidePx, limits::kMaxImageSidePx);
  png_set_read_fn(png, s, PngRead);
  png_read_info(png, info);
  const png_uint_32 width = png_get_image_width(png, info), height = png_get_image_height(png, info);
  const int bit_depth = png_get_bit_depth(png, info), colour_type = png_get_color_type(png, info);
  const bool has_trns = png_get_valid(png, info, PNG_INFO_tRNS) != 0;
  const int type = colour == ImageColour::kBgr ? CV_8UC3 : PngUnchangedType(colour_type, bit_depth, has_trns);
  const int channels = CV_MAT_CN(type);
  if (bit_depth == 16 && CV_MAT_DEPTH(type) == CV_8U) png_set_strip_16(png);
  if (colour_type == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
  if ((colour_type & PNG_COLOR_MASK_COLOR) == 0 && bit_depth < 8) png_set_expand_gray_1_2_4_to_8(png);
  if (has_trns && channels == 4) png_set_tRNS_to_alpha(png);
  if ((colour_type & PNG_COLOR_MASK_COLOR) == 0 && channels >= 3) png_set_gray_to_rgb(png);
  if (channels < 4) png_set_strip_alpha(png);
  if (channels >= 3) png_set_bgr(png);
  if (CV_MAT_DEPTH(type) == CV_16U) png_set_swap(png);  // PNG is big-endian
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  const std::size_t row_bytes = static_cast<std::size_t>(width) * channels * (CV_MAT_DEPTH(type) == CV_16U ? 2 : 1);
  if (png_get_rowbytes(png, info) != row_bytes) png_error(png, "unexpected row layout after conversion");
  s->image.create(static_cast<int>(height), static_cast<int>(width), type);
  s->rows.resize(height);
  for (png_uint_32 r = 0; r < height; ++r) s->rows[r] = s->image.ptr<png_byte>(static_cast<int>(r));
  png_read_image(png, s->rows.data());
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  return true;
}

cv::Mat DecodePng(const std::uint8_t* data, std::size_t size, ImageColour colour, const std::string& name) {
  auto s = std::make_unique<PngState>();
  s->data = data;
  s->size = size;
  if (!DecodePngInto(s.get(), colour))
    throw std::runtime_error("'" + name + "': cannot decode the PNG: " + s->message);
  return s->image;
}

// ------------------------------------------------------------------ JPEG

struct JpegError {
  jpeg_error_mgr mgr;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX] = {0};
};

void JpegErrorExit(j_common_ptr cinfo) {
  auto* e = reinterpret_cast<JpegError*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, e->message);
  std::longjmp(e->jump, 1);
}

void JpegOutputMessage(j_common_ptr) {}  // warnings (corrupt data that decodes anyway) are not reported

struct JpegState {
  jpeg_decompress_struct cinfo;
  JpegError error;
  cv::Mat image;
  bool unsupported_colour = false;
};

bool DecodeJpegInto(JpegState* s, const std::uint8_t* data, std::size_t size, ImageColour colour) {
  s->cinfo.err = jpeg_std_error(&s->error.mgr);
  s->error.mgr.error_exit = JpegErrorExit;
  s->error.mgr.output_message = JpegOutputMessage;
  if (setjmp(s->error.jump)) {
    jpeg_destroy_decompress(&s->cinfo);
    return false;
  }
  jpeg_create_decompress(&s->cinfo);
  jpeg_mem_src(&s->cinfo, data, static_cast<unsigned long>(size));
  jpeg_read_header(&s->cinfo, TRUE);
  if (s->cinfo.image_width > static_cast<JDIMENSION>(limits::kMaxImageSidePx) ||
      s->cinfo.image_height > static_cast<JDIMENSION>(limits::kMaxImageSidePx)) {
    std::snprintf(s->error.message, sizeof s->error.message, "%u x %u px, beyond the %d px allowed per side",
                  s->cinfo.image_width, s->cinfo.image_height, limits::kMaxImageSidePx);
    jpeg_destroy_decompress(&s->cinfo);
    return false;
  }
  const J_COLOR_SPACE in = s->cinfo.jpeg_color_space;
  if (in != JCS_GRAYSCALE && in != JCS_YCbCr && in != JCS_RGB) {
    s->unsupported_colour = true;  // CMYK, YCCK: OpenCV converts those
    jpeg_destroy_decompress(&s->cinfo);
    return false;
  }
  const bool grey = in == JCS_GRAYSCALE && colour == ImageColour::kUnchanged;
  s->cinfo.out_color_space = grey ? JCS_GRAYSCALE : JCS_EXT_BGR;
  jpeg_start_decompress(&s->cinfo);
  s->image.create(static_cast<int>(s->cinfo.output_height), static_cast<int>(s->cinfo.output_width),
                  grey ? CV_8UC1 : CV_8UC3);
  while (s->cinfo.output_scanline < s->cinfo.output_height) {
    JSAMPROW row = s->image.ptr<JSAMPLE>(static_cast<int>(s->cinfo.output_scanline));
    jpeg_read_scanlines(&s->cinfo, &row, 1);
  }
  jpeg_finish_decompress(&s->cinfo);
  jpeg_destroy_decompress(&s->cinfo);
  return true;
}

std::vector<std::uint8_t> ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("'" + path + "': cannot open the file");
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) throw std::runtime_error("'" + path + "': cannot read the file");
  in.seekg(0);
  std::vector<std::uint8_t> bytes(static_cast<std::size_t>(size));
  if (size > 0 && !in.read(reinterpret_cast<char*>(bytes.data()), size))
    throw std::runtime_error("'" + path + "': cannot read the file");
  return bytes;
}

int CvFlags(ImageColour colour) { return colour == ImageColour::kBgr ? cv::IMREAD_COLOR : cv::IMREAD_UNCHANGED; }

}  // namespace

bool IsPngSignature(const std::uint8_t* data, std::size_t size) {
  return size >= 8 && png_sig_cmp(data, 0, 8) == 0;
}

bool IsJpegSignature(const std::uint8_t* data, std::size_t size) {
  return size >= 3 && data[0] == 0xFF && data[1] == 0xD8 && data[2] == 0xFF;
}

cv::Mat DecodeImageBytes(const std::uint8_t* data, std::size_t size, ImageColour colour, const std::string& name) {
  if (IsPngSignature(data, size)) return DecodePng(data, size, colour, name);
  if (IsJpegSignature(data, size)) {
    auto s = std::make_unique<JpegState>();
    if (DecodeJpegInto(s.get(), data, size, colour)) return s->image;
    if (!s->unsupported_colour)
      throw std::runtime_error("'" + name + "': cannot decode the JPEG: " + s->error.message);
  }
  const std::vector<std::uint8_t> bytes(data, data + size);
  cv::Mat image = PluginImdecode(bytes, CvFlags(colour), "'" + name + "'");
  if (image.empty()) throw std::runtime_error("'" + name + "': cannot decode the image (corrupt or unsupported)");
  return image;
}

cv::Mat DecodeImageFile(const std::string& path, ImageColour colour, const std::string& what) {
  CheckImageHeaderSize(path, what);  // before decoding: a small file may decode to gigabytes
  std::uint8_t head[8] = {0};
  std::size_t got = 0;
  {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error("'" + path + "': cannot open the " + what);
    in.read(reinterpret_cast<char*>(head), sizeof head);
    got = static_cast<std::size_t>(in.gcount());
  }
  if (IsPngSignature(head, got) || IsJpegSignature(head, got)) {
    const std::vector<std::uint8_t> bytes = ReadWholeFile(path);
    return DecodeImageBytes(bytes.data(), bytes.size(), colour, path);
  }
  cv::Mat image = PluginImread(path, CvFlags(colour));
  if (image.empty()) throw std::runtime_error("'" + path + "': cannot decode the " + what + " (corrupt or unsupported)");
  return image;
}

std::vector<std::uint8_t> EncodePng(const cv::Mat& image, const std::string& name) {
  const int depth = image.depth(), channels = image.channels();
  if (image.empty() || (depth != CV_8U && depth != CV_16U) || (channels != 1 && channels != 3 && channels != 4))
    throw std::runtime_error("cannot encode '" + name + "' as PNG: " +
                             (image.empty() ? std::string("empty image")
                                            : "type " + std::to_string(image.type()) +
                                                  " is not 8 or 16 bit with 1, 3 or 4 channels"));
  std::vector<std::uint8_t> out;
  auto s = std::make_unique<PngState>();
  s->out = &out;
  s->rows.resize(static_cast<std::size_t>(image.rows));
  for (int r = 0; r < image.rows; ++r) s->rows[static_cast<std::size_t>(r)] = const_cast<png_bytep>(image.ptr<png_byte>(r));
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, s.get(), PngError, PngWarning);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_write_struct(&png, nullptr);
    throw std::runtime_error("cannot encode '" + name + "' as PNG: out of memory");
  }
  PngState* state = s.get();
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    throw std::runtime_error("cannot encode '" + name + "' as PNG: " + state->message);
  }
  png_set_write_fn(png, state, PngWrite, PngFlush);
  png_set_compression_level(png, 1);  // cv::imencode's default: previews are written every frame
  const int colour_type = channels == 1 ? PNG_COLOR_TYPE_GRAY : channels == 3 ? PNG_COLOR_TYPE_RGB : PNG_COLOR_TYPE_RGB_ALPHA;
  png_set_IHDR(png, info, static_cast<png_uint_32>(image.cols), static_cast<png_uint_32>(image.rows),
               depth == CV_16U ? 16 : 8, colour_type, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  if (channels >= 3) png_set_bgr(png);
  if (depth == CV_16U) png_set_swap(png);
  png_write_image(png, state->rows.data());
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  return out;
}

}  // namespace umbra
