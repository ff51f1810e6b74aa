// io/image_codec.h against OpenCV's own codecs (linked into this test only):
// every PNG layout libpng can write and the JPEGs OpenCV writes decode to
// the matrix cv::imdecode gives, and EncodePng writes what cv::imdecode
// reads back exactly. Plus: the plugin is loaded only for other formats, and
// the programs do not load OpenCV's imgcodecs at start.
#include "io/image_codec.h"

#include <png.h>
#include <unistd.h>
#include <zlib.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "io/cv_plugin.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

struct PngSpec {
  int colour_type;
  int bit_depth;
  bool interlaced = false;
  bool trns = false;  // a tRNS chunk (palette: per entry; grey, RGB: one colour)
};

void AppendBytes(png_structp png, png_bytep data, png_size_t length) {
  auto* out = static_cast<std::vector<std::uint8_t>*>(png_get_io_ptr(png));
  out->insert(out->end(), data, data + length);
}

// A 13 x 7 PNG of the given layout with varied samples, written by libpng.
std::vector<std::uint8_t> MakePng(const PngSpec& spec) {
  const int w = 13, h = 7;
  int samples = 1;
  if (spec.colour_type == PNG_COLOR_TYPE_RGB) samples = 3;
  if (spec.colour_type == PNG_COLOR_TYPE_RGB_ALPHA) samples = 4;
  if (spec.colour_type == PNG_COLOR_TYPE_GRAY_ALPHA) samples = 2;
  const int max = (1 << spec.bit_depth) - 1;
  // Unpacked samples, then packed into rows as PNG stores them (big-endian).
  std::vector<std::vector<std::uint8_t>> rows(h);
  for (int y = 0; y < h; ++y) {
    std::vector<int> values;
    for (int x = 0; x < w; ++x)
      for (int s = 0; s < samples; ++s) values.push_back((x * 37 + y * 91 + s * 53 + x * y * 7) % (max + 1));
    std::vector<std::uint8_t>& row = rows[static_cast<size_t>(y)];
    if (spec.bit_depth == 16) {
      for (int v : values) {
        row.push_back(static_cast<std::uint8_t>(v >> 8));
        row.push_back(static_cast<std::uint8_t>(v & 0xFF));
      }
    } else if (spec.bit_depth == 8) {
      for (int v : values) row.push_back(static_cast<std::uint8_t>(v));
    } else {
      const int per_byte = 8 / spec.bit_depth;
      row.assign((values.size() + per_byte - 1) / per_byte, 0);
      for (size_t i = 0; i < values.size(); ++i)
        row[i / per_byte] |= static_cast<std::uint8_t>(values[i] << (8 - spec.bit_depth * (1 + i % per_byte)));
    }
  }
  std::vector<std::uint8_t> out;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  if (setjmp(png_jmpbuf(png))) {
    ADD_FAILURE() << "libpng could not write the fixture";
    png_destroy_write_struct(&png, &info);
    return {};
  }
  png_set_write_fn(png, &out, AppendBytes, nullptr);
  png_set_IHDR(png, info, w, h, spec.bit_depth, spec.colour_type,
               spec.interlaced ? PNG_INTERLACE_ADAM7 : PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  std::array<png_color, 256> palette{};
  std::array<png_byte, 256> alpha{};
  if (spec.colour_type == PNG_COLOR_TYPE_PALETTE) {
    for (int i = 0; i <= max; ++i) {
      palette[static_cast<size_t>(i)] = {static_cast<png_byte>(i * 7), static_cast<png_byte>(255 - i),
                                         static_cast<png_byte>(i * 3 + 1)};
      alpha[static_cast<size_t>(i)] = static_cast<png_byte>(i * 11);
    }
    png_set_PLTE(png, info, palette.data(), max + 1);
    if (spec.trns) png_set_tRNS(png, info, alpha.data(), max + 1, nullptr);
  } else if (spec.trns) {
    png_color_16 colour{};
    colour.gray = colour.red = colour.green = colour.blue = static_cast<png_uint_16>(max / 3);
    png_set_tRNS(png, info, nullptr, 0, &colour);
  }
  png_write_info(png, info);
  std::vector<png_bytep> pointers;
  for (auto& r : rows) pointers.push_back(r.data());
  png_write_image(png, pointers.data());
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  return out;
}

void ExpectSameMat(const cv::Mat& ours, const cv::Mat& opencv, const std::string& what) {
  ASSERT_FALSE(opencv.empty()) << what << ": OpenCV did not decode it";
  ASSERT_EQ(ours.type(), opencv.type()) << what;
  ASSERT_EQ(ours.size(), opencv.size()) << what;
  cv::Mat diff;
  cv::absdiff(ours.reshape(1), opencv.reshape(1), diff);
  EXPECT_EQ(cv::countNonZero(diff), 0) << what << ": samples differ";
}

cv::Mat OpenCvDecode(const std::vector<std::uint8_t>& bytes, int flags) {
  return cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<std::uint8_t*>(bytes.data())),
                      flags);
}

TEST(ImageCodec, EveryPngLayoutDecodesAsOpenCvDecodesIt) {
  std::vector<PngSpec> specs;
  for (int depth : {1, 2, 4, 8, 16}) specs.push_back({PNG_COLOR_TYPE_GRAY, depth});
  specs.push_back({PNG_COLOR_TYPE_GRAY, 8, false, true});
  specs.push_back({PNG_COLOR_TYPE_GRAY, 16, true, false});
  for (int depth : {8, 16}) {
    specs.push_back({PNG_COLOR_TYPE_GRAY_ALPHA, depth});
    specs.push_back({PNG_COLOR_TYPE_RGB, depth});
    specs.push_back({PNG_COLOR_TYPE_RGB, depth, true, false});
    specs.push_back({PNG_COLOR_TYPE_RGB, depth, false, true});
    specs.push_back({PNG_COLOR_TYPE_RGB_ALPHA, depth});
  }
  for (int depth : {1, 2, 4, 8}) {
    specs.push_back({PNG_COLOR_TYPE_PALETTE, depth});
    specs.push_back({PNG_COLOR_TYPE_PALETTE, depth, false, true});
  }
  specs.push_back({PNG_COLOR_TYPE_PALETTE, 8, true, true});
  for (const PngSpec& spec : specs) {
    const std::vector<std::uint8_t> png = MakePng(spec);
    ASSERT_FALSE(png.empty());
    const std::string what = "colour type " + std::to_string(spec.colour_type) + ", " +
                             std::to_string(spec.bit_depth) + " bit" + (spec.interlaced ? ", interlaced" : "") +
                             (spec.trns ? ", tRNS" : "");
    ExpectSameMat(DecodeImageBytes(png.data(), png.size(), ImageColour::kUnchanged, "fixture"),
                  OpenCvDecode(png, cv::IMREAD_UNCHANGED), what + " (unchanged)");
    ExpectSameMat(DecodeImageBytes(png.data(), png.size(), ImageColour::kBgr, "fixture"),
                  OpenCvDecode(png, cv::IMREAD_COLOR), what + " (colour)");
  }
}

cv::Mat Pattern(int type) {
  cv::Mat m(23, 31, type);
  const int channels = m.channels();
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x)
      for (int c = 0; c < channels; ++c) {
        const int v = (x * 29 + y * 61 + c * 97 + x * y) % 256;
        if (m.depth() == CV_16U)
          m.ptr<std::uint16_t>(y)[x * channels + c] = static_cast<std::uint16_t>(v * 257 + x);
        else
          m.ptr<std::uint8_t>(y)[x * channels + c] = static_cast<std::uint8_t>(v);
      }
  return m;
}

TEST(ImageCodec, JpegDecodesAsOpenCvDecodesIt) {
  for (const int type : {CV_8UC1, CV_8UC3}) {
    for (const bool progressive : {false, true}) {
      std::vector<std::uint8_t> jpeg;
      ASSERT_TRUE(cv::imencode(".jpg", Pattern(type), jpeg, {cv::IMWRITE_JPEG_QUALITY, 90,
                                                            cv::IMWRITE_JPEG_PROGRESSIVE, progressive ? 1 : 0}));
      const std::string what = std::string(type == CV_8UC1 ? "grey" : "colour") + (progressive ? ", progressive" : "");
      ExpectSameMat(DecodeImageBytes(jpeg.data(), jpeg.size(), ImageColour::kUnchanged, "fixture"),
                    OpenCvDecode(jpeg, cv::IMREAD_UNCHANGED), what + " (unchanged)");
      ExpectSameMat(DecodeImageBytes(jpeg.data(), jpeg.size(), ImageColour::kBgr, "fixture"),
                    OpenCvDecode(jpeg, cv::IMREAD_COLOR), what + " (colour)");
    }
  }
}

TEST(ImageCodec, EncodePngRoundTripsThroughOpenCv) {
  for (const int type : {CV_8UC1, CV_8UC3, CV_8UC4, CV_16UC1, CV_16UC3, CV_16UC4}) {
    const cv::Mat image = Pattern(type);
    const std::vector<std::uint8_t> png = EncodePng(image, "pattern");
    ExpectSameMat(OpenCvDecode(png, cv::IMREAD_UNCHANGED), image, "type " + std::to_string(type));
    ExpectSameMat(DecodeImageBytes(png.data(), png.size(), ImageColour::kUnchanged, "pattern"), image,
                  "type " + std::to_string(type) + " (ours)");
  }
  // A view into a larger matrix (rows not contiguous) is written as the view.
  const cv::Mat big = Pattern(CV_8UC3);
  const cv::Mat view = big(cv::Rect(3, 2, 11, 9));
  const std::vector<std::uint8_t> png = EncodePng(view, "view");
  ExpectSameMat(OpenCvDecode(png, cv::IMREAD_UNCHANGED), view.clone(), "view");
}

TEST(ImageCodec, RefusesWhatItCannotEncode) {
  EXPECT_THROW(EncodePng(cv::Mat(), "empty.png"), std::runtime_error);
  try {
    EncodePng(cv::Mat(4, 4, CV_32FC1, cv::Scalar(0.5)), "float.png");
    FAIL() << "a float image was encoded";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("float.png"), std::string::npos) << e.what();
  }
  EXPECT_THROW(EncodePng(cv::Mat(4, 4, CV_8UC2, cv::Scalar(1, 2)), "two.png"), std::runtime_error);
}

TEST(ImageCodec, BrokenFilesGiveErrorsNamingThem) {
  const std::vector<std::uint8_t> png = EncodePng(Pattern(CV_8UC3), "pattern");
  for (const std::size_t keep : {std::size_t{8}, std::size_t{30}, png.size() / 2, png.size() - 13}) {
    try {
      DecodeImageBytes(png.data(), keep, ImageColour::kUnchanged, "cut.png");
      FAIL() << "a PNG cut to " << keep << " of " << png.size() << " bytes decoded";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("cut.png"), std::string::npos) << e.what();
    }
  }
  std::vector<std::uint8_t> corrupt = png;
  for (std::size_t i = 40; i < corrupt.size(); i += 7) corrupt[i] ^= 0x5A;
  EXPECT_THROW(DecodeImageBytes(corrupt.data(), corrupt.size(), ImageColour::kUnchanged, "corrupt.png"),
               std::runtime_error);
  std::vector<std::uint8_t> jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", Pattern(CV_8UC3), jpeg));
  try {
    DecodeImageBytes(jpeg.data(), 20, ImageColour::kBgr, "cut.jpg");
    FAIL() << "a JPEG cut to 20 bytes decoded";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cut.jpg"), std::string::npos) << e.what();
  }
  // A PNG header stating more than the side limit is refused before any row is read.
  // (the width 65567 in IHDR, its CRC made right: libpng's own limit, not a CRC error, refuses it)
  std::vector<std::uint8_t> huge = png;
  huge[16] = 0x00;
  huge[17] = 0x01;
  const uLong crc = crc32(crc32(0L, Z_NULL, 0), huge.data() + 12, 17);  // "IHDR" and its 13 bytes
  for (int i = 0; i < 4; ++i) huge[29 + i] = static_cast<std::uint8_t>(crc >> (24 - 8 * i));
  try {
    DecodeImageBytes(huge.data(), huge.size(), ImageColour::kUnchanged, "huge.png");
    FAIL() << "a 65567 px wide PNG decoded";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("huge.png"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("limit"), std::string::npos) << e.what();
  }
}

TEST(ImageCodec, OtherFormatsLoadTheOpenCvModuleOnlyWhenNeeded) {
  const fs::path dir = fs::temp_directory_path() / ("umbra_image_codec_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const cv::Mat image = Pattern(CV_8UC3);
  const std::string png = (dir / "a.png").string(), jpg = (dir / "a.jpg").string(), bmp = (dir / "a.bmp").string();
  ASSERT_TRUE(cv::imwrite(png, image));
  ASSERT_TRUE(cv::imwrite(jpg, image));
  ASSERT_TRUE(cv::imwrite(bmp, image));
  ExpectSameMat(DecodeImageFile(png), image, "png file");
  ExpectSameMat(DecodeImageFile(jpg), cv::imread(jpg, cv::IMREAD_UNCHANGED), "jpeg file");
  EXPECT_FALSE(CvPluginLoaded()) << "PNG and JPEG need no module";
  ExpectSameMat(DecodeImageFile(bmp), image, "bmp file");
  EXPECT_TRUE(CvPluginLoaded()) << CvPluginPath();
  fs::remove_all(dir);
}

TEST(ImageCodec, AMissingModuleIsAClearError) {
  // In a fresh child (re-executed), whose module is not loaded yet.
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const std::string bmp = (fs::temp_directory_path() / ("umbra_codec_" + std::to_string(::getpid()) + ".bmp")).string();
  ASSERT_TRUE(cv::imwrite(bmp, Pattern(CV_8UC1)));
  ASSERT_EXIT(
      {
        ::setenv("UMBRA_CV_PLUGIN", "/nonexistent/libumbra_cv_codecs.so", 1);
        try {
          DecodeImageFile(bmp);
        } catch (const std::runtime_error& e) {
          const std::string m = e.what();
          std::fprintf(stderr, "%s\n", m.c_str());
          std::exit(m.find(bmp) != std::string::npos && m.find("/nonexistent/libumbra_cv_codecs.so") != std::string::npos
                        ? 0
                        : 1);
        }
        std::exit(2);
      },
      ::testing::ExitedWithCode(0), "cannot load OpenCV's codec module");
  fs::remove(bmp);
}

// The programs start without OpenCV's imgcodecs and videoio (and the ~230
// libraries behind them): the dynamic loader's own list of what it loaded.
TEST(ImageCodec, ProgramsDoNotLoadOpenCvCodecsAtStart) {
  const char* binary_dir = std::getenv("UMBRA_BINARY_DIR");
  ASSERT_NE(binary_dir, nullptr);
  for (const std::string program : {"cli/umbra", "daemon/umbrad-main"}) {
    const std::string path = std::string(binary_dir) + "/" + program;
    ASSERT_TRUE(fs::exists(path)) << path;
    const std::string log = (fs::temp_directory_path() / ("umbra_ld_" + std::to_string(::getpid()))).string();
    const std::string command = "LD_DEBUG=libs '" + path + "' --help > /dev/null 2> '" + log + "'";
    ASSERT_EQ(std::system(command.c_str()), 0) << command;
    std::ifstream in(log);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    fs::remove(log);
    EXPECT_NE(text.find("libopencv_core"), std::string::npos) << "LD_DEBUG said nothing useful for " << program;
    EXPECT_EQ(text.find("libopencv_imgcodecs"), std::string::npos) << program << " loads imgcodecs";
    EXPECT_EQ(text.find("libopencv_videoio"), std::string::npos) << program << " loads videoio";
  }
}

}  // namespace
}  // namespace umbra
