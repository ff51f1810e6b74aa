#include "io/assets.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "io/exr_io.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

// Independent of the decoder under test.
std::string EncodeBase64(const std::vector<char>& bytes) {
  static const char* kAlphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (std::size_t i = 0; i < bytes.size(); i += 3) {
    const std::size_t n = std::min<std::size_t>(3, bytes.size() - i);
    std::uint32_t chunk = 0;
    for (std::size_t k = 0; k < 3; ++k)
      chunk = (chunk << 8) | (k < n ? static_cast<unsigned char>(bytes[i + k]) : 0u);
    for (std::size_t k = 0; k < 4; ++k) out += k <= n ? kAlphabet[(chunk >> (18 - 6 * k)) & 63] : '=';
  }
  return out;
}

std::vector<char> ReadBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<char>(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

// A small HDRI in the npm package's form: RGB with one negative value.
EnvImage SmallHdri() {
  EnvImage image = EnvImage::Zeros(8, 16, 3);
  for (int r = 0; r < 8; ++r)
    for (int c = 0; c < 16; ++c)
      for (int k = 0; k < 3; ++k) image.at(r, c, k) = 0.25f * (r + 1) + 0.01f * c + k;
  image.at(2, 5, 1) = -3.0f;
  return image;
}

fs::path WriteExrJs(const fs::path& dir, const std::string& name, const EnvImage& image) {
  const fs::path exr = dir / (name + ".source.exr");
  WriteEnvExr(exr.string(), image, {});
  const fs::path js = dir / (name + ".exr.js");
  WriteText(js, "export default 'data:application/exr;base64," + EncodeBase64(ReadBytes(exr)) + "'\n");
  fs::remove(exr);
  return js;
}

TEST(Base64, DecodesWithAndWithoutPadding) {
  for (const std::string& text : {std::string(""), std::string("a"), std::string("ab"), std::string("abc"),
                                  std::string("abcd"), std::string("\x00\xff\x10 binary", 10)}) {
    const std::vector<char> bytes(text.begin(), text.end());
    std::string encoded = EncodeBase64(bytes);
    EXPECT_EQ(DecodeBase64(encoded, "t"), bytes) << encoded;
    while (!encoded.empty() && encoded.back() == '=') encoded.pop_back();
    EXPECT_EQ(DecodeBase64(encoded, "t"), bytes) << encoded;
  }
  const std::string error = ErrorOf([] { DecodeBase64("QUJD RA==", "sky.exr.js"); });
  EXPECT_NE(error.find("sky.exr.js"), std::string::npos) << error;
  EXPECT_NE(error.find("offset 4"), std::string::npos) << error;
  EXPECT_NE(ErrorOf([] { DecodeBase64("QUJDR", "odd.exr.js"); }).find("odd.exr.js"), std::string::npos);
}

TEST(ConvertHdriJs, RoundTripClampsNegatives) {
  const fs::path dir = testing::ScratchDir("hdri_js");
  const EnvImage image = SmallHdri();
  const fs::path js = WriteExrJs(dir, "tiny", image);
  const fs::path out = dir / "tiny.exr";
  const HdriConversion result = ConvertHdriJs(js.string(), out.string());
  EXPECT_EQ(result.name, "tiny");
  EXPECT_EQ(result.output, out.string());
  EXPECT_EQ(result.width, 16);
  EXPECT_EQ(result.height, 8);
  EXPECT_EQ(result.negatives_clamped, 1);
  EXPECT_EQ(result.min_value, -3.0f);
  EXPECT_FALSE(result.skipped);

  std::map<std::string, std::string> attributes;
  const EnvImage back = ReadExr(out.string(), &attributes);
  ASSERT_EQ(back.channels, 3);
  ASSERT_EQ(back.height, 8);
  ASSERT_EQ(back.width, 16);
  for (int r = 0; r < 8; ++r)
    for (int c = 0; c < 16; ++c)
      for (int k = 0; k < 3; ++k) EXPECT_EQ(back.at(r, c, k), std::max(0.0f, image.at(r, c, k)));
  EXPECT_EQ(attributes.at("source"), "tiny.exr.js");
  EXPECT_EQ(attributes.at("negatives_clamped"), "1");
  EXPECT_EQ(attributes.at("kind"), "hdri");
  fs::remove_all(dir);
}

TEST(ConvertHdriJs, GreyHdriBecomesRgb) {
  const fs::path dir = testing::ScratchDir("hdri_grey");
  EnvImage grey = EnvImage::Zeros(4, 8, 1);
  for (float& v : grey.data) v = 0.75f;
  const fs::path js = WriteExrJs(dir, "grey", grey);
  ConvertHdriJs(js.string(), (dir / "grey.exr").string());
  const EnvImage back = ReadExr((dir / "grey.exr").string());
  EXPECT_EQ(back.channels, 3);
  EXPECT_EQ(back.at(3, 7, 2), 0.75f);
  fs::remove_all(dir);
}

TEST(ConvertHdriJs, BadFilesAreErrorsNamingTheFile) {
  const fs::path dir = testing::ScratchDir("hdri_bad");
  const fs::path no_url = dir / "no_url.exr.js";
  WriteText(no_url, "export default 'hello'\n");
  EXPECT_NE(ErrorOf([&] { ConvertHdriJs(no_url.string(), (dir / "a.exr").string()); }).find("no_url.exr.js"),
            std::string::npos);
  const fs::path bad_char = dir / "bad_char.exr.js";
  WriteText(bad_char, "export default 'data:application/exr;base64,di8x*QIA'\n");
  const std::string error = ErrorOf([&] { ConvertHdriJs(bad_char.string(), (dir / "b.exr").string()); });
  EXPECT_NE(error.find("bad_char.exr.js"), std::string::npos) << error;
  EXPECT_NE(error.find("'*'"), std::string::npos) << error;
  const fs::path not_exr = dir / "not_exr.exr.js";
  WriteText(not_exr, "export default 'data:application/exr;base64," +
                         EncodeBase64(std::vector<char>(100, 'x')) + "'\n");
  EXPECT_NE(
      ErrorOf([&] { ConvertHdriJs(not_exr.string(), (dir / "c.exr").string()); }).find("not_exr.exr.js"),
      std::string::npos);
  const fs::path unclosed = dir / "unclosed.exr.js";
  WriteText(unclosed, "export default 'data:application/exr;base64,QUJD");
  EXPECT_NE(ErrorOf([&] { ConvertHdriJs(unclosed.string(), (dir / "d.exr").string()); }).find("unclosed"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] {
              ConvertHdriJs((dir / "missing.exr.js").string(), (dir / "e.exr").string());
            }).find("missing.exr.js"),
            std::string::npos);
  for (const char* out : {"a.exr", "b.exr", "c.exr", "d.exr", "e.exr"}) EXPECT_FALSE(fs::exists(dir / out));
  fs::remove_all(dir);
}

TEST(ConvertAllHdris, ConvertsEveryFileAndSkipsUpToDateOutputs) {
  const fs::path dir = testing::ScratchDir("hdri_all");
  const fs::path in = dir / "hdri";
  fs::create_directories(in);
  const fs::path a = WriteExrJs(in, "alpha", SmallHdri());
  const fs::path b = WriteExrJs(in, "beta", SmallHdri());
  WriteText(in / "alpha.exr.d.ts", "declare const url: string; export default url;\n");
  const auto past = fs::file_time_type::clock::now() - std::chrono::hours(1);
  fs::last_write_time(a, past);
  fs::last_write_time(b, past);

  const fs::path out = dir / "converted";
  const std::vector<HdriConversion> first = ConvertAllHdris(in.string(), out.string());
  ASSERT_EQ(first.size(), 2u);
  EXPECT_EQ(first[0].name, "alpha");
  EXPECT_EQ(first[1].name, "beta");
  EXPECT_FALSE(first[0].skipped);
  EXPECT_TRUE(fs::exists(out / "alpha.exr"));
  EXPECT_TRUE(fs::exists(out / "beta.exr"));

  const std::vector<HdriConversion> second = ConvertAllHdris(in.string(), out.string());
  ASSERT_EQ(second.size(), 2u);
  EXPECT_TRUE(second[0].skipped);
  EXPECT_TRUE(second[1].skipped);
  EXPECT_EQ(second[0].negatives_clamped, 1);
  EXPECT_EQ(second[0].min_value, -3.0f);
  EXPECT_EQ(second[0].width, 16);

  fs::last_write_time(b, fs::file_time_type::clock::now() + std::chrono::hours(1));
  const std::vector<HdriConversion> third = ConvertAllHdris(in.string(), out.string());
  EXPECT_TRUE(third[0].skipped);
  EXPECT_FALSE(third[1].skipped);

  EXPECT_NE(ErrorOf([&] { ConvertAllHdris((dir / "nope").string(), out.string()); }).find("nope"),
            std::string::npos);
  fs::remove_all(dir);
}

// The real npm file, where scripts/setup.sh put it (.cache/npm; or
// UMBRA_PMNDRS_HDRI_DIR): missing fails under CI, skips otherwise.
TEST(ConvertHdriJs, RealPmndrsPark) {
  const char* override_dir = std::getenv("UMBRA_PMNDRS_HDRI_DIR");
  const fs::path dir = override_dir && *override_dir
                           ? fs::path(override_dir)
                           : testing::SourceDir() / ".cache" / "npm" / "node_modules" / "@pmndrs" / "assets" / "hdri";
  const fs::path js = dir / "park.exr.js";
  if (!fs::exists(js)) {
    const char* ci = std::getenv("CI");
    if (ci && *ci) FAIL() << js << " is missing and CI is set: run scripts/setup.sh first";
    GTEST_SKIP() << "skipped: " << js << " missing (run scripts/setup.sh)";
  }
  const fs::path scratch = testing::ScratchDir("hdri_park");
  const HdriConversion result = ConvertHdriJs(js.string(), (scratch / "park.exr").string());
  EXPECT_EQ(result.width, 512);
  EXPECT_EQ(result.height, 256);
  EXPECT_GT(result.negatives_clamped, 0) << "the DWAB-compressed HDRIs all decode with negative values";
  EXPECT_LT(result.min_value, 0.0f);
  const EnvImage back = ReadExr((scratch / "park.exr").string());
  for (const float v : back.data) {
    ASSERT_TRUE(std::isfinite(v));
    ASSERT_GE(v, 0.0f);
  }
  fs::remove_all(scratch);
}

TEST(ConvertHdriJs, ConvertedParkAssetIfPresent) {
  UMBRA_REQUIRE_ASSET(park, "hdri/park.exr");
  std::map<std::string, std::string> attributes;
  const EnvImage image = ReadExr(park.string(), &attributes);
  EXPECT_EQ(image.width, 512);
  EXPECT_EQ(image.height, 256);
  EXPECT_EQ(image.channels, 3);
  EXPECT_EQ(attributes["source"], "park.exr.js");
  for (const float v : image.data) ASSERT_GE(v, 0.0f);
}

}  // namespace
}  // namespace umbra
