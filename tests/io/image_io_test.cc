#include "io/image_io.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "estimator/conventions.h"
#include "estimator/equirect.h"
#include "io/image_header.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

double SrgbToLinear(double e) { return e <= 0.04045 ? e / 12.92 : std::pow((e + 0.055) / 1.055, 2.4); }

CameraModel MakeCamera(int width, int height) {
  CameraModel camera;
  camera.width = width;
  camera.height = height;
  camera.fx = camera.fy = width;
  camera.cx = (width - 1) / 2.0;
  camera.cy = (height - 1) / 2.0;
  return camera;
}

InputOptions Input(Encoding encoding, double gamma = 2.2) {
  InputOptions input;
  input.encoding = encoding;
  input.gamma = gamma;
  return input;
}

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

void WritePng(const fs::path& path, const cv::Mat& image) { ASSERT_TRUE(cv::imwrite(path.string(), image)); }

bool AllFinite(const Eigen::MatrixXf& values) { return values.allFinite(); }

class ImageIoTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("image_io"); }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(ImageIoTest, Srgb8BitIsLinearisedExactlyAndBgrBecomesRgb) {
  cv::Mat image(12, 16, CV_8UC3);
  for (int v = 0; v < image.rows; ++v)
    for (int u = 0; u < image.cols; ++u) {
      const int base = (v * image.cols + u) % 240;                      // stays below the saturation level
      image.at<cv::Vec3b>(v, u) = cv::Vec3b(base, base / 2, base / 3);  // B, G, R
    }
  WritePng(dir_ / "srgb8.png", image);
  const ModelFrame frame =
      LoadModelFrame((dir_ / "srgb8.png").string(), MakeCamera(16, 12), Input(Encoding::kSrgb), 16, 12);
  ASSERT_EQ(frame.channels, 3);
  ASSERT_EQ(frame.values.rows(), 16 * 12);
  EXPECT_EQ(frame.saturated_native, 0);
  EXPECT_EQ(frame.invalid_model, 0);
  EXPECT_EQ(frame.source, (dir_ / "srgb8.png").string());
  for (int p = 0; p < 16 * 12; ++p) {
    const int base = p % 240;
    EXPECT_NEAR(frame.values(p, 0), SrgbToLinear((base / 3) / 255.0), 1e-6) << p;  // R
    EXPECT_NEAR(frame.values(p, 1), SrgbToLinear((base / 2) / 255.0), 1e-6) << p;  // G
    EXPECT_NEAR(frame.values(p, 2), SrgbToLinear(base / 255.0), 1e-6) << p;        // B
  }
}

TEST_F(ImageIoTest, Gamma16BitAndLinear16BitGreyAreLinearised) {
  cv::Mat image(8, 8, CV_16UC1);
  for (int v = 0; v < 8; ++v)
    for (int u = 0; u < 8; ++u)
      image.at<std::uint16_t>(v, u) = static_cast<std::uint16_t>(1000 * (v * 8 + u));
  WritePng(dir_ / "grey16.png", image);
  const ModelFrame gamma =
      LoadModelFrame((dir_ / "grey16.png").string(), MakeCamera(8, 8), Input(Encoding::kGamma, 1.8), 8, 8);
  const ModelFrame linear =
      LoadModelFrame((dir_ / "grey16.png").string(), MakeCamera(8, 8), Input(Encoding::kLinear), 8, 8);
  ASSERT_EQ(gamma.channels, 1);
  for (int p = 0; p < 64; ++p) {
    const double e = 1000.0 * p / 65535.0;
    EXPECT_NEAR(gamma.values(p, 0), std::pow(e, 1.8), 1e-6);
    EXPECT_NEAR(linear.values(p, 0), e, 1e-6);
  }
}

TEST_F(ImageIoTest, AreaAverageOfLinearValuesOverExactBlocks) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> level(0, 60000);
  cv::Mat image(48, 64, CV_16UC3);
  for (int v = 0; v < 48; ++v)
    for (int u = 0; u < 64; ++u) image.at<cv::Vec3w>(v, u) = cv::Vec3w(level(rng), level(rng), level(rng));
  WritePng(dir_ / "big.png", image);
  for (const Encoding encoding : {Encoding::kSrgb, Encoding::kLinear}) {
    const ModelFrame frame =
        LoadModelFrame((dir_ / "big.png").string(), MakeCamera(64, 48), Input(encoding), 16, 12);
    ASSERT_EQ(frame.width, 16);
    ASSERT_EQ(frame.height, 12);
    for (int mv = 0; mv < 12; ++mv)
      for (int mu = 0; mu < 16; ++mu)
        for (int c = 0; c < 3; ++c) {
          double sum = 0;
          for (int dv = 0; dv < 4; ++dv)
            for (int du = 0; du < 4; ++du) {
              const double e = image.at<cv::Vec3w>(4 * mv + dv, 4 * mu + du)[2 - c] / 65535.0;
              sum += encoding == Encoding::kSrgb ? SrgbToLinear(e) : e;
            }
          EXPECT_NEAR(frame.values(mv * 16 + mu, c), sum / 16, 2e-6) << mu << "," << mv << "," << c;
        }
  }
}

TEST_F(ImageIoTest, SaturatedPixelInvalidatesItsFootprint) {
  cv::Mat image(48, 64, CV_8UC3, cv::Scalar(100, 100, 100));
  image.at<cv::Vec3b>(9, 5) = cv::Vec3b(100, 255, 100);  // green channel saturated at (u 5, v 9)
  WritePng(dir_ / "sat.png", image);
  const ModelFrame frame =
      LoadModelFrame((dir_ / "sat.png").string(), MakeCamera(64, 48), Input(Encoding::kSrgb), 16, 12);
  EXPECT_EQ(frame.saturated_native, 1);
  EXPECT_EQ(frame.invalid_model, 1);
  EXPECT_EQ(frame.valid[2 * 16 + 1], 0);
  EXPECT_EQ(frame.valid[2 * 16 + 2], 1);
  EXPECT_EQ(frame.valid[0], 1);

  // Non-integer ratio: every model pixel whose footprint overlaps the pixel is dropped, nothing far away.
  const ModelFrame odd =
      LoadModelFrame((dir_ / "sat.png").string(), MakeCamera(64, 48), Input(Encoding::kSrgb), 20, 15);
  EXPECT_GE(odd.invalid_model, 1);
  EXPECT_LE(odd.invalid_model, 4);
  const int mu = static_cast<int>(5.5 * 20 / 64), mv = static_cast<int>(9.5 * 15 / 48);
  EXPECT_EQ(odd.valid[mv * 20 + mu], 0);
  EXPECT_EQ(odd.valid[14 * 20 + 19], 1);

  // A lower saturation level catches every pixel.
  InputOptions strict = Input(Encoding::kSrgb);
  strict.saturation = 100.0 / 255.0;
  const ModelFrame all = LoadModelFrame((dir_ / "sat.png").string(), MakeCamera(64, 48), strict, 16, 12);
  EXPECT_EQ(all.saturated_native, 64 * 48);
  EXPECT_EQ(all.invalid_model, 16 * 12);
}

TEST_F(ImageIoTest, WrongAspectRatioNamesBothSizes) {
  WritePng(dir_ / "square.png", cv::Mat(64, 64, CV_8UC3, cv::Scalar::all(10)));
  const std::string error = ErrorOf([&] {
    LoadModelFrame((dir_ / "square.png").string(), MakeCamera(64, 48), Input(Encoding::kSrgb), 16, 12);
  });
  EXPECT_NE(error.find("square.png"), std::string::npos) << error;
  EXPECT_NE(error.find("frame is 64x64"), std::string::npos) << error;
  EXPECT_NE(error.find("camera is 64x48"), std::string::npos) << error;
}

TEST_F(ImageIoTest, SameAspectOtherSizeIsAcceptedAndRescalesTheCamera) {
  cv::Mat image(48, 64, CV_8UC1);
  cv::randu(image, 0, 240);
  WritePng(dir_ / "small.png", image);
  const ModelFrame native =
      LoadModelFrame((dir_ / "small.png").string(), MakeCamera(64, 48), Input(Encoding::kSrgb), 16, 12);
  const ModelFrame rescaled =
      LoadModelFrame((dir_ / "small.png").string(), MakeCamera(128, 96), Input(Encoding::kSrgb), 16, 12);
  EXPECT_EQ(rescaled.invalid_model, 0);
  EXPECT_LT((native.values - rescaled.values).cwiseAbs().maxCoeff(), 1e-7);
}

TEST_F(ImageIoTest, MonoTakesRec709LuminanceOfLinearValues) {
  cv::Mat image(4, 4, CV_8UC3, cv::Scalar(30, 120, 200));  // B, G, R
  WritePng(dir_ / "colour.png", image);
  InputOptions input = Input(Encoding::kSrgb);
  input.mono = true;
  const ModelFrame frame = LoadModelFrame((dir_ / "colour.png").string(), MakeCamera(4, 4), input, 2, 2);
  ASSERT_EQ(frame.channels, 1);
  const double expected = 0.2126 * SrgbToLinear(200 / 255.0) + 0.7152 * SrgbToLinear(120 / 255.0) +
                          0.0722 * SrgbToLinear(30 / 255.0);
  for (int p = 0; p < 4; ++p) EXPECT_NEAR(frame.values(p, 0), expected, 1e-6);
}

TEST_F(ImageIoTest, NonFiniteExrPixelsAreInvalidAndNeverSpread) {
  EnvImage exr = EnvImage::Zeros(48, 64, 3);
  for (std::size_t i = 0; i < exr.data.size(); ++i) exr.data[i] = 0.25f + 0.001f * (i % 97);
  exr.at(3, 3, 1) = std::numeric_limits<float>::quiet_NaN();
  exr.at(40, 60, 0) = std::numeric_limits<float>::infinity();
  exr.at(20, 30, 2) = 7.5f;  // linear: far above 1 is fine, no saturation test
  WriteEnvExr((dir_ / "frame.exr").string(), exr, {});
  // Encoding is ignored for EXR frames.
  const ModelFrame frame =
      LoadModelFrame((dir_ / "frame.exr").string(), MakeCamera(64, 48), Input(Encoding::kSrgb), 16, 12);
  EXPECT_TRUE(AllFinite(frame.values));
  EXPECT_EQ(frame.invalid_native, 2);
  EXPECT_EQ(frame.saturated_native, 0);
  EXPECT_EQ(frame.invalid_model, 2);
  EXPECT_EQ(frame.valid[0 * 16 + 0], 0);
  EXPECT_EQ(frame.valid[10 * 16 + 15], 0);
  EXPECT_EQ(frame.valid[5 * 16 + 7], 1);
  double sum = 0;
  for (int dv = 0; dv < 4; ++dv)
    for (int du = 0; du < 4; ++du) sum += exr.at(20 + dv, 28 + du, 2);
  EXPECT_NEAR(frame.values(5 * 16 + 7, 2), sum / 16, 1e-5);
}

TEST_F(ImageIoTest, ExrMaskChannelDropsPixels) {
  EnvImage exr = EnvImage::Zeros(8, 8, 1);
  exr.mask.assign(64, 1);
  exr.mask[7 * 8 + 7] = 0;
  WriteEnvExr((dir_ / "masked.exr").string(), exr, {});
  const ModelFrame frame =
      LoadModelFrame((dir_ / "masked.exr").string(), MakeCamera(8, 8), Input(Encoding::kLinear), 4, 4);
  EXPECT_EQ(frame.invalid_native, 1);
  EXPECT_EQ(frame.invalid_model, 1);
  EXPECT_EQ(frame.valid[15], 0);
}

TEST_F(ImageIoTest, PrepareFromMemoryReadsBgrFloatAsLinear) {
  cv::Mat image(6, 8, CV_32FC3, cv::Scalar(0.1, 0.2, 3.0));  // B, G, R; linear
  const ModelFrame frame =
      PrepareModelFrame(image, true, MakeCamera(8, 6), Input(Encoding::kSrgb), 4, 3, "camera0 frame 17");
  ASSERT_EQ(frame.channels, 3);
  EXPECT_EQ(frame.source, "camera0 frame 17");
  EXPECT_NEAR(frame.values(0, 0), 3.0, 1e-6);
  EXPECT_NEAR(frame.values(0, 1), 0.2, 1e-6);
  EXPECT_NEAR(frame.values(0, 2), 0.1, 1e-6);
  // Encoded float input gets the saturation test and the curve.
  cv::Mat encoded(6, 8, CV_32FC1, cv::Scalar(0.5));
  encoded.at<float>(0, 0) = 1.0f;
  const ModelFrame e =
      PrepareModelFrame(encoded, false, MakeCamera(8, 6), Input(Encoding::kSrgb), 8, 6, "enc");
  EXPECT_EQ(e.saturated_native, 1);
  EXPECT_NEAR(e.values(1, 0), SrgbToLinear(0.5), 1e-6);
  // Linear integer input is refused; so is a bad size.
  EXPECT_NE(ErrorOf([&] {
              PrepareModelFrame(cv::Mat(6, 8, CV_8UC1), true, MakeCamera(8, 6), Input(Encoding::kSrgb), 4, 3,
                                "x");
            }).find("x:"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] {
              PrepareModelFrame(cv::Mat(5, 8, CV_8UC1), false, MakeCamera(8, 6), Input(Encoding::kSrgb), 4, 3,
                                "cam");
            }).find("cam: frame is 8x5 but the camera is 8x6"),
            std::string::npos);
}

// Distorts an ideal image with k1 (exactly as OpenCV's model does), then checks
// that undistortion puts a dot back where the pinhole camera sees it.
TEST_F(ImageIoTest, UndistortionPutsADotBackWithinHalfAPixel) {
  CameraModel camera = MakeCamera(320, 240);
  camera.fx = camera.fy = 300;
  camera.cx = 159.5;
  camera.cy = 119.5;
  const double k1 = 0.3;
  camera.distortion = {k1, 0, 0, 0};
  const double dot_u = 250, dot_v = 60, sigma = 3;
  auto ideal = [&](double u, double v) {
    return 0.1 + std::exp(-((u - dot_u) * (u - dot_u) + (v - dot_v) * (v - dot_v)) / (2 * sigma * sigma));
  };
  cv::Mat distorted(240, 320, CV_32FC1);
  for (int vd = 0; vd < 240; ++vd)
    for (int ud = 0; ud < 320; ++ud) {
      const double xd = (ud - camera.cx) / camera.fx, yd = (vd - camera.cy) / camera.fy;
      double xu = xd, yu = yd;
      for (int it = 0; it < 100; ++it) {  // invert x_d = x_u (1 + k1 r_u^2)
        const double factor = 1 + k1 * (xu * xu + yu * yu);
        xu = xd / factor;
        yu = yd / factor;
      }
      distorted.at<float>(vd, ud) =
          static_cast<float>(ideal(xu * camera.fx + camera.cx, yu * camera.fy + camera.cy));
    }
  auto centroid = [](const Eigen::MatrixXf& values, int width, double u0, double v0, double radius, double* u,
                     double* v) {
    double sw = 0, su = 0, sv = 0;
    for (int y = static_cast<int>(v0 - radius); y <= static_cast<int>(v0 + radius); ++y)
      for (int x = static_cast<int>(u0 - radius); x <= static_cast<int>(u0 + radius); ++x) {
        const double w = std::max(0.0, values(y * width + x, 0) - 0.1);
        sw += w;
        su += w * x;
        sv += w * y;
      }
    *u = su / sw;
    *v = sv / sw;
  };
  CameraModel pinhole = camera;
  pinhole.distortion.clear();
  const ModelFrame raw =
      PrepareModelFrame(distorted, true, pinhole, Input(Encoding::kLinear), 320, 240, "raw");
  double u, v;
  centroid(raw.values, 320, dot_u, dot_v, 15, &u, &v);
  EXPECT_GT(std::hypot(u - dot_u, v - dot_v), 3.0) << "the test's distortion is too weak to prove anything";

  const ModelFrame frame =
      PrepareModelFrame(distorted, true, camera, Input(Encoding::kLinear), 320, 240, "dist");
  centroid(frame.values, 320, dot_u, dot_v, 12, &u, &v);
  EXPECT_NEAR(u, dot_u, 0.5);
  EXPECT_NEAR(v, dot_v, 0.5);
  // Pincushion: the undistorted corners lie outside the sensor and are dropped, the centre is kept.
  EXPECT_EQ(frame.valid[0], 0);
  EXPECT_EQ(frame.valid[239 * 320 + 319], 0);
  EXPECT_EQ(frame.valid[120 * 320 + 160], 1);
  EXPECT_TRUE(AllFinite(frame.values));

  // At half resolution (pixel centres: u' + 0.5 = (u + 0.5) / 2), through the cached maps again.
  const ModelFrame half =
      PrepareModelFrame(distorted, true, camera, Input(Encoding::kLinear), 160, 120, "half");
  centroid(half.values, 160, (dot_u + 0.5) / 2 - 0.5, (dot_v + 0.5) / 2 - 0.5, 7, &u, &v);
  EXPECT_NEAR(u, (dot_u + 0.5) / 2 - 0.5, 0.25);
  EXPECT_NEAR(v, (dot_v + 0.5) / 2 - 0.5, 0.25);
}

TEST_F(ImageIoTest, Png16AndExrFramesRoundTripThroughLoadModelFrame) {
  const int width = 24, height = 16;
  Eigen::MatrixXf linear(width * height, 3);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> unit(0.0f, 0.98f);
  for (Eigen::Index i = 0; i < linear.size(); ++i) linear.data()[i] = unit(rng);
  InputOptions input = Input(Encoding::kSrgb);
  input.saturation = 1.01;  // nothing saturates
  for (const Encoding encoding : {Encoding::kSrgb, Encoding::kGamma, Encoding::kLinear}) {
    input.encoding = encoding;
    input.gamma = 2.4;
    const fs::path path = dir_ / "frame16.png";
    WriteFramePng16(path.string(), linear, width, height, 3, encoding, 2.4);
    const ModelFrame back = LoadModelFrame(path.string(), MakeCamera(width, height), input, width, height);
    EXPECT_LT((back.values - linear).cwiseAbs().maxCoeff(), 5e-5) << static_cast<int>(encoding);
  }
  std::vector<std::uint8_t> valid(width * height, 1);
  valid[5] = 0;
  WriteFrameExr((dir_ / "frame.exr").string(), linear, width, height, 3, valid, {{"kind", "frame"}});
  const ModelFrame exr =
      LoadModelFrame((dir_ / "frame.exr").string(), MakeCamera(width, height), input, width, height);
  EXPECT_EQ(exr.valid, valid);
  for (Eigen::Index p = 0; p < linear.rows(); ++p) {
    if (!valid[p]) continue;
    for (int c = 0; c < 3; ++c) EXPECT_EQ(exr.values(p, c), linear(p, c));
  }
}

TEST_F(ImageIoTest, PreviewsHaveTheExpectedSizeAndColours) {
  EnvImage diff = EnvImage::Zeros(8, 16, 1);
  diff.at(2, 3, 0) = 1.0f;
  diff.at(5, 10, 0) = -1.0f;
  diff.mask.assign(8 * 16, 1);
  diff.mask[7 * 16 + 0] = 0;
  const fs::path path = dir_ / "diff.png";
  WriteEnvPreviewPng(path.string(), diff, PreviewKind::kDifferential, 8);
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
  const cv::Mat png = cv::imread(path.string(), cv::IMREAD_COLOR);
  ASSERT_EQ(png.rows, 64);
  ASSERT_EQ(png.cols, 128);
  const cv::Vec3b positive = png.at<cv::Vec3b>(2 * 8 + 4, 3 * 8 + 4);  // BGR
  const cv::Vec3b negative = png.at<cv::Vec3b>(5 * 8 + 4, 10 * 8 + 4);
  const cv::Vec3b zero = png.at<cv::Vec3b>(1 * 8 + 4, 1 * 8 + 4);
  const cv::Vec3b dropped = png.at<cv::Vec3b>(7 * 8 + 4, 0 * 8 + 1);
  EXPECT_GT(positive[2], positive[0] + 100);
  EXPECT_GT(negative[0], negative[2] + 100);
  EXPECT_GT(zero[0], 220);
  EXPECT_EQ(zero[0], zero[2]);
  EXPECT_EQ(dropped[0], dropped[2]);
  EXPECT_LE(dropped[0], 120);

  EnvImage absolute = EnvImage::Zeros(4, 8, 3);
  for (std::size_t i = 0; i < absolute.data.size(); ++i) absolute.data[i] = 0.5f;
  absolute.at(1, 1, 0) = 100.0f;
  WriteEnvPreviewPng((dir_ / "abs.png").string(), absolute, PreviewKind::kAbsolute, 3);
  const cv::Mat abs_png = cv::imread((dir_ / "abs.png").string(), cv::IMREAD_COLOR);
  ASSERT_EQ(abs_png.rows, 12);
  ASSERT_EQ(abs_png.cols, 24);
  // The 99th percentile is the grey level (one bright texel of 32): it maps to 0.9 -> sRGB 243.
  EXPECT_NEAR(abs_png.at<cv::Vec3b>(0, 0)[1], 243, 1);
  EXPECT_EQ(abs_png.at<cv::Vec3b>(4, 4)[2], 255);

  Eigen::MatrixXf model = Eigen::MatrixXf::Constant(6 * 4, 1, 0.2f);
  std::vector<std::uint8_t> valid(24, 1);
  valid[3] = 0;
  WriteModelImagePng((dir_ / "model.png").string(), model, 6, 4, valid, PreviewKind::kAbsolute, 2);
  const cv::Mat model_png = cv::imread((dir_ / "model.png").string(), cv::IMREAD_COLOR);
  EXPECT_EQ(model_png.rows, 8);
  EXPECT_EQ(model_png.cols, 12);
  WriteModelImagePng((dir_ / "model_diff.png").string(), model, 6, 4, {}, PreviewKind::kDifferential);
  EXPECT_EQ(cv::imread((dir_ / "model_diff.png").string()).cols, 6);
  EXPECT_NE(ErrorOf([&] {
              WriteModelImagePng((dir_ / "bad.png").string(), model, 5, 4, {}, PreviewKind::kAbsolute);
            }).find("bad.png"),
            std::string::npos);
}

// ------------------------------------------------------------------ HDRIs

double Power(const EnvImage& image, int channel) {
  const EnvGrid grid{image.height, image.width};
  double power = 0;
  for (int r = 0; r < image.height; ++r)
    for (int c = 0; c < image.width; ++c) power += image.at(r, c, channel) * grid.SolidAngle(r);
  return power;
}

// CRC-32 (PNG chunks), so that a patched IHDR still makes a valid PNG.
std::uint32_t Crc32(const unsigned char* data, std::size_t size) {
  std::uint32_t crc = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < size; ++i) {
    crc ^= data[i];
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

void PutBe32(unsigned char* p, std::uint32_t v) {
  p[0] = static_cast<unsigned char>(v >> 24);
  p[1] = static_cast<unsigned char>(v >> 16);
  p[2] = static_cast<unsigned char>(v >> 8);
  p[3] = static_cast<unsigned char>(v);
}

// A small PNG whose IHDR claims 30000 x 30000 (the real one of 937 KB decoded
// to 8 GB in 19.5 s and was accepted): refused from its header, before decoding.
TEST_F(ImageIoTest, AnImageWhoseHeaderExceedsTheLimitIsRefusedBeforeDecoding) {
  std::vector<unsigned char> png;
  ASSERT_TRUE(cv::imencode(".png", cv::Mat(8, 8, CV_8UC1, cv::Scalar(100)), png));
  PutBe32(png.data() + 16, 30000);
  PutBe32(png.data() + 20, 30000);
  PutBe32(png.data() + 29, Crc32(png.data() + 12, 17));  // CRC over "IHDR" + 13 data bytes
  const fs::path path = dir_ / "bomb.png";
  {
    std::ofstream out(path, std::ios::binary);
    out.write(reinterpret_cast<const char*>(png.data()), static_cast<std::streamsize>(png.size()));
  }
  try {
    LoadModelFrame(path.string(), MakeCamera(30000, 30000), Input(Encoding::kSrgb), 8, 8);
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("30000 x 30000 px, beyond the 16384 x 16384"), std::string::npos)
        << e.what();
  }
}

// OpenCV picks its decoder from the content: a "frame" that is DICOM (the
// preamble and "DICM" at byte 128) went to GDCM, which allocates an element's
// stated length (2 GB from 161 bytes: the frame fuzz target). Formats other
// than the ones the project reads are refused before decoding, naming them.
TEST_F(ImageIoTest, OtherFormatsThanTheProjectsAreRefusedBeforeDecoding) {
  std::string dicom(128, '\0');
  dicom += "DICM";
  dicom += std::string("\x02\x00\x10\x00OB\x00\x00\xff\xff\xff\x7f", 12);
  const fs::path path = dir_ / "frame.png";
  {
    std::ofstream out(path, std::ios::binary);
    out.write(dicom.data(), static_cast<std::streamsize>(dicom.size()));
  }
  try {
    LoadModelFrame(path.string(), MakeCamera(64, 64), Input(Encoding::kSrgb), 8, 8);
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("is not a PNG, JPEG, PNM (P1-P6), BMP, TIFF or OpenEXR file"),
              std::string::npos)
        << e.what();
  }
  const cv::Mat tiff(8, 8, CV_8UC1, cv::Scalar(9));
  ASSERT_TRUE(cv::imwrite((dir_ / "frame.tif").string(), tiff));
  EXPECT_NO_THROW(CheckImageHeaderSize((dir_ / "frame.tif").string(), "frame"));
}

TEST_F(ImageIoTest, HeaderSizesOfEveryKnownFormat) {
  const cv::Mat grey(30, 40, CV_8UC1, cv::Scalar(7));
  for (const char* ext : {".png", ".jpg", ".pgm", ".ppm", ".bmp"}) {
    const fs::path path = dir_ / (std::string("small") + ext);
    const cv::Mat image = std::string(ext) == ".ppm" || std::string(ext) == ".jpg" ? cv::Mat(30, 40, CV_8UC3) : grey;
    ASSERT_TRUE(cv::imwrite(path.string(), image)) << ext;
    const auto size = ReadImageHeaderSize(path.string());
    ASSERT_TRUE(size.has_value()) << ext;
    EXPECT_EQ(size->width, 40) << ext;
    EXPECT_EQ(size->height, 30) << ext;
  }
  const fs::path exr = dir_ / "small.exr";
  WriteFrameExr(exr.string(), Eigen::MatrixXf::Constant(40 * 30, 1, 0.5f), 40, 30, 1);
  const auto size = ReadImageHeaderSize(exr.string());
  ASSERT_TRUE(size.has_value());
  EXPECT_EQ(size->width, 40);
  EXPECT_EQ(size->height, 30);
  EXPECT_FALSE(ReadImageHeaderSize((dir_ / "nothing.png").string()).has_value());
  EXPECT_NO_THROW(CheckImageHeaderSize(exr.string(), "frame"));
  EXPECT_THROW(CheckImageHeaderSize(exr.string(), "frame", 39), std::runtime_error);
}

std::vector<unsigned char> ReadFileBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<unsigned char>(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void WriteFileBytes(const fs::path& path, const std::vector<unsigned char>& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}

std::uint32_t GetLe(const std::vector<unsigned char>& b, std::size_t at, int bytes) {
  std::uint32_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | b.at(at + static_cast<std::size_t>(i));
  return v;
}

void PutLe(std::vector<unsigned char>* b, std::size_t at, int bytes, std::uint32_t v) {
  for (int i = 0; i < bytes; ++i) b->at(at + static_cast<std::size_t>(i)) = static_cast<unsigned char>(v >> (8 * i));
}

// A little-endian TIFF (what cv::imwrite writes here) of `image`, as bytes.
std::vector<unsigned char> TiffBytes(const fs::path& dir, const cv::Mat& image) {
  const fs::path path = dir / "encoded.tif";
  EXPECT_TRUE(cv::imwrite(path.string(), image));
  std::vector<unsigned char> tiff = ReadFileBytes(path);
  EXPECT_TRUE(tiff.size() > 8 && tiff[0] == 'I' && tiff[1] == 'I' && GetLe(tiff, 2, 2) == 42);
  return tiff;
}

// The offset of entry `tag` in the first IFD of a little-endian TIFF.
std::size_t TiffEntry(const std::vector<unsigned char>& tiff, int tag) {
  const std::size_t ifd = GetLe(tiff, 4, 4);
  for (std::size_t i = 0, n = GetLe(tiff, ifd, 2); i < n; ++i)
    if (GetLe(tiff, ifd + 2 + 12 * i, 2) == static_cast<std::uint32_t>(tag)) return ifd + 2 + 12 * i;
  ADD_FAILURE() << "no tag " << tag;
  return 0;
}

// Sets entry `tag` to one LONG (the value fits the entry's own 4 bytes).
void SetTiffLong(std::vector<unsigned char>* tiff, int tag, std::uint32_t value) {
  const std::size_t entry = TiffEntry(*tiff, tag);
  PutLe(tiff, entry + 2, 2, 4);
  PutLe(tiff, entry + 4, 4, 1);
  PutLe(tiff, entry + 8, 4, value);
}

// TIFF's size comes from the first IFD's ImageWidth and ImageLength, like the
// other formats' from their headers; a small TIFF still reads, and a
// big-endian one is read in its own byte order.
TEST_F(ImageIoTest, TiffSizeIsReadFromItsFirstIfd) {
  const fs::path path = dir_ / "small.tif";
  ASSERT_TRUE(cv::imwrite(path.string(), cv::Mat(30, 40, CV_8UC1, cv::Scalar(7))));
  const auto size = ReadImageHeaderSize(path.string());
  ASSERT_TRUE(size.has_value());
  EXPECT_EQ(size->width, 40);
  EXPECT_EQ(size->height, 30);
  EXPECT_NO_THROW(CheckImageHeaderSize(path.string(), "frame"));
  EXPECT_NE(ErrorOf([&] { CheckImageHeaderSize(path.string(), "frame", 39); }).find("40 x 30 px, beyond the 39 x 39"),
            std::string::npos);
  const ModelFrame frame = LoadModelFrame(path.string(), MakeCamera(40, 30), Input(Encoding::kLinear), 8, 6);
  EXPECT_EQ(frame.native_width, 40);
  EXPECT_NEAR(frame.values(0, 0), 7.0 / 255, 1e-6);

  // MM, 42, IFD at 8: two entries, ImageWidth SHORT 300 (in the entry's first two bytes), ImageLength LONG 200.
  const std::vector<unsigned char> big_endian = {
      'M', 'M', 0, 42, 0, 0, 0, 8, 0, 2,                // header, 2 entries
      1,   0,   0, 3,  0, 0, 0, 1, 0x01, 0x2C, 0, 0,    // 256 SHORT 1: 300
      1,   1,   0, 4,  0, 0, 0, 1, 0,    0,    0, 200,  // 257 LONG 1: 200
      0,   0,   0, 0};                                  // no next IFD
  const fs::path mm = dir_ / "big_endian.tif";
  WriteFileBytes(mm, big_endian);
  const auto mm_size = ReadImageHeaderSize(mm.string());
  ASSERT_TRUE(mm_size.has_value());
  EXPECT_EQ(mm_size->width, 300);
  EXPECT_EQ(mm_size->height, 200);
}

// A small TIFF whose IFD claims 100000 x 100000 (10^10 pixels): refused from
// its header, naming the file, before libtiff or OpenCV see it.
TEST_F(ImageIoTest, ATiffWhoseHeaderExceedsTheLimitIsRefusedBeforeDecoding) {
  std::vector<unsigned char> tiff = TiffBytes(dir_, cv::Mat(8, 8, CV_8UC1, cv::Scalar(100)));
  SetTiffLong(&tiff, 256, 100000);
  SetTiffLong(&tiff, 257, 100000);
  const fs::path path = dir_ / "bomb.tif";
  WriteFileBytes(path, tiff);
  const std::string error =
      ErrorOf([&] { LoadModelFrame(path.string(), MakeCamera(64, 64), Input(Encoding::kSrgb), 8, 8); });
  EXPECT_NE(error.find(path.string()), std::string::npos) << error;
  EXPECT_NE(error.find("100000 x 100000 px, beyond the 16384 x 16384 px allowed"), std::string::npos) << error;
}

// A TIFF header that libtiff would find broken is an error naming the file and
// what is wrong, from the header check: the IFD offset beyond the file, the
// header cut short, an IFD running past the end, no ImageWidth, BigTIFF.
TEST_F(ImageIoTest, ABrokenTiffHeaderIsAnErrorNamingTheFile) {
  const std::vector<unsigned char> good = TiffBytes(dir_, cv::Mat(8, 8, CV_8UC1, cv::Scalar(100)));
  std::vector<unsigned char> beyond = good;
  PutLe(&beyond, 4, 4, static_cast<std::uint32_t>(good.size() + 1000));
  const std::vector<unsigned char> cut(good.begin(), good.begin() + 6);
  std::vector<unsigned char> runs_past = good;
  PutLe(&runs_past, GetLe(good, 4, 4), 2, 4000);
  std::vector<unsigned char> no_width = good;
  PutLe(&no_width, TiffEntry(good, 256), 2, 999);
  std::vector<unsigned char> bigtiff = good;
  PutLe(&bigtiff, 2, 2, 43);
  const std::pair<const char*, std::string> cases[] = {
      {"ifd_beyond.tif", "first TIFF IFD offset " + std::to_string(good.size() + 1000) + " is outside the file (" +
                             std::to_string(good.size()) + " bytes)"},
      {"cut.tif", "TIFF header is cut short (6 of 8 bytes)"},
      {"runs_past.tif", "states 4000 entries of 12 bytes, more than the"},
      {"no_width.tif", "first TIFF IFD has no ImageWidth (tag 256)"},
      {"bigtiff.tif", "BigTIFF"}};
  const std::vector<unsigned char>* bytes[] = {&beyond, &cut, &runs_past, &no_width, &bigtiff};
  for (std::size_t i = 0; i < std::size(cases); ++i) {
    const fs::path path = dir_ / cases[i].first;
    WriteFileBytes(path, *bytes[i]);
    const std::string error =
        ErrorOf([&] { LoadModelFrame(path.string(), MakeCamera(8, 8), Input(Encoding::kSrgb), 8, 8); });
    EXPECT_NE(error.find("'" + path.string() + "': the frame's "), std::string::npos) << error;
    EXPECT_NE(error.find(cases[i].second), std::string::npos) << error;
  }
  const fs::path path = dir_ / "good.tif";
  WriteFileBytes(path, good);
  EXPECT_NO_THROW(LoadModelFrame(path.string(), MakeCamera(8, 8), Input(Encoding::kSrgb), 8, 8));
}

// libtiff allocates a whole tile per read: a tiled header whose tiles are
// larger than its image rounded up to 16 and than 1024, or not multiples of
// 16, is refused from the header; 16 x 32 or 256 x 256 tiles over a 40 x 30
// image are not.
TEST_F(ImageIoTest, ATiffWhoseTilesExceedItsImageIsRefused) {
  auto tiled = [](std::uint32_t tile_width, std::uint32_t tile_length) {
    // II, 42, IFD at 8: four entries, each one LONG: 256 = 40, 257 = 30, 322, 323.
    std::vector<unsigned char> b = {'I', 'I', 42, 0, 8, 0, 0, 0, 4, 0};
    for (const auto& [tag, value] : {std::pair<std::uint32_t, std::uint32_t>{256, 40}, {257, 30},
                                     {322, tile_width}, {323, tile_length}}) {
      for (int i = 0; i < 2; ++i) b.push_back(static_cast<unsigned char>(tag >> (8 * i)));
      b.insert(b.end(), {4, 0, 1, 0, 0, 0});
      for (int i = 0; i < 4; ++i) b.push_back(static_cast<unsigned char>(value >> (8 * i)));
    }
    b.insert(b.end(), {0, 0, 0, 0});
    return b;
  };
  const std::pair<std::vector<unsigned char>, std::string> cases[] = {
      {tiled(1u << 30, 16), "TIFF TileWidth (tag 322) is 1073741824: a tile side must be a positive multiple of 16, "
                            "at most 1024 for an image width of 40"},
      {tiled(16, 1040), "TIFF TileLength (tag 323) is 1040"},
      {tiled(16, 40), "TIFF TileLength (tag 323) is 40"},
      {tiled(16, 0), "TIFF TileLength (tag 323) is 0"}};
  for (std::size_t i = 0; i < std::size(cases); ++i) {
    const fs::path path = dir_ / ("tiled_" + std::to_string(i) + ".tif");
    WriteFileBytes(path, cases[i].first);
    const std::string error = ErrorOf([&] { CheckImageHeaderSize(path.string(), "frame"); });
    EXPECT_NE(error.find(path.string()), std::string::npos) << error;
    EXPECT_NE(error.find(cases[i].second), std::string::npos) << error;
  }
  for (const auto& [w, h] : {std::pair<std::uint32_t, std::uint32_t>{16, 32}, {256, 256}}) {
    const fs::path fine = dir_ / ("tiled_" + std::to_string(w) + ".tif");
    WriteFileBytes(fine, tiled(w, h));
    const auto size = ReadImageHeaderSize(fine.string());
    ASSERT_TRUE(size.has_value());
    EXPECT_EQ(size->width, 40);
    EXPECT_NO_THROW(CheckImageHeaderSize(fine.string(), "frame")) << w << " x " << h;
  }
}

TEST(ResampleEquirect, ConstantMapStaysConstant) {
  EnvImage source = EnvImage::Zeros(100, 200, 3);  // 3.125 source rows per target row
  for (int r = 0; r < 100; ++r)
    for (int c = 0; c < 200; ++c) {
      source.at(r, c, 0) = 0.5f;
      source.at(r, c, 1) = 1.0f;
      source.at(r, c, 2) = 2.0f;
    }
  for (const double rotation : {0.0, 17.0, -100.0}) {
    const EnvImage env = ResampleEquirect(source, 32, 64, rotation);
    ASSERT_EQ(env.height, 32);
    ASSERT_EQ(env.width, 64);
    ASSERT_EQ(env.channels, 3);
    for (int r = 0; r < 32; ++r)
      for (int c = 0; c < 64; ++c) {
        EXPECT_NEAR(env.at(r, c, 0), 0.5, 5e-6);
        EXPECT_NEAR(env.at(r, c, 1), 1.0, 1e-5);
        EXPECT_NEAR(env.at(r, c, 2), 2.0, 2e-5);
      }
  }
}

TEST(ResampleEquirect, TotalPowerIsPreserved) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> value(0.0f, 10.0f);
  for (const auto& [h, w] : std::vector<std::pair<int, int>>{{50, 100}, {256, 512}, {16, 32}, {33, 47}}) {
    EnvImage source = EnvImage::Zeros(h, w, 3);
    for (float& v : source.data) v = value(rng);
    const EnvImage env = ResampleEquirect(source, 32, 64, 37.3);
    for (int c = 0; c < 3; ++c) {
      const double expected = Power(source, c);
      EXPECT_NEAR(Power(env, c) / expected, 1.0, 1e-5) << h << "x" << w << " channel " << c;
    }
  }
}

TEST(ResampleEquirect, BrightPixelLandsInItsTexel) {
  const EnvGrid grid{32, 64};
  for (const double rotation : {0.0, 90.0, -45.0, 400.0}) {
    EnvImage source = EnvImage::Zeros(256, 512, 1);
    source.at(40, 100, 0) = 1000.0f;
    const EnvImage env = ResampleEquirect(source, 32, 64, rotation);
    // The source pixel's centre direction, rotated about +Z.
    const double theta = kPi * 40.5 / 256, phi = 2 * kPi * 100.5 / 512 + rotation * kPi / 180;
    int row, col;
    grid.TexelOf(AnglesToDirection(theta, phi), &row, &col);
    EXPECT_EQ(row, 5);
    int hits = 0;
    for (int r = 0; r < 32; ++r)
      for (int c = 0; c < 64; ++c)
        if (env.at(r, c, 0) > 0) {
          ++hits;
          EXPECT_EQ(r, row);
          EXPECT_EQ(c, col) << "rotation " << rotation;
          EXPECT_EQ(env.at(r, c, 1), env.at(r, c, 0));  // grey replicated to RGB
        }
    EXPECT_EQ(hits, 1);
    const EnvGrid source_grid{256, 512};
    EXPECT_NEAR(env.at(row, col, 0), 1000.0 * source_grid.SolidAngle(40) / grid.SolidAngle(row), 1e-3);
  }
}

TEST(ResampleEquirect, NegativeAndNonFiniteValuesAreClampedAndCounted) {
  EnvImage source = EnvImage::Zeros(4, 8, 3);
  for (float& v : source.data) v = 1.0f;
  source.at(0, 0, 0) = -3.0f;
  source.at(1, 1, 2) = -0.5f;
  source.at(2, 2, 1) = std::numeric_limits<float>::quiet_NaN();
  HdriStats stats;
  const EnvImage env = ResampleEquirect(source, 2, 4, 0.0, &stats);
  EXPECT_EQ(stats.negatives, 2);
  EXPECT_EQ(stats.non_finite, 1);
  EXPECT_EQ(stats.min_value, -3.0f);
  for (const float v : env.data) {
    EXPECT_TRUE(std::isfinite(v));
    EXPECT_GE(v, 0.0f);
  }
}

TEST(LoadHdriAsEnv, ReadsAFileOntoTheGrid) {
  const fs::path dir = testing::ScratchDir("hdri_load");
  EnvImage source = EnvImage::Zeros(16, 32, 1);
  for (float& v : source.data) v = 2.0f;
  source.at(3, 4, 0) = -1.0f;
  WriteEnvExr((dir / "sky.exr").string(), source, {});
  HdriStats stats;
  const EnvImage env = LoadHdriAsEnv((dir / "sky.exr").string(), 8, 16, 0.0, &stats);
  EXPECT_EQ(env.channels, 3);
  EXPECT_EQ(stats.negatives, 1);
  EXPECT_NEAR(env.at(7, 15, 2), 2.0, 1e-6);
  EXPECT_LT(env.at(1, 2, 0), 2.0f);
  EXPECT_NE(ErrorOf([&] { LoadHdriAsEnv((dir / "none.exr").string(), 8, 16); }).find("none.exr"),
            std::string::npos);
  fs::remove_all(dir);
}

TEST(LoadHdriAsEnv, ConvertedParkAssetIfPresent) {
  UMBRA_REQUIRE_ASSET(park, "hdri/park.exr");
  HdriStats stats;
  const EnvImage env = LoadHdriAsEnv(park.string(), 32, 64, 0.0, &stats);
  EXPECT_EQ(stats.negatives, 0) << "converted assets are already clamped";
  double total = 0;
  for (const float v : env.data) {
    ASSERT_TRUE(std::isfinite(v));
    total += v;
  }
  EXPECT_GT(total, 0);
}

}  // namespace
}  // namespace umbra
