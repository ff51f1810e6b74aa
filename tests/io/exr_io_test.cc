#include "io/exr_io.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "tests/support/test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

EnvImage Ramp(int height, int width, int channels) {
  EnvImage image = EnvImage::Zeros(height, width, channels);
  for (int r = 0; r < height; ++r)
    for (int c = 0; c < width; ++c)
      for (int k = 0; k < channels; ++k)
        image.at(r, c, k) =
            0.001f * r - 0.37f * c + 10.0f * k + 1.0f / (1 + r + c);  // not half-representable
  return image;
}

std::vector<char> ReadBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<char>(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void ExpectSame(const EnvImage& a, const EnvImage& b) {
  ASSERT_EQ(a.height, b.height);
  ASSERT_EQ(a.width, b.width);
  ASSERT_EQ(a.channels, b.channels);
  ASSERT_EQ(a.data.size(), b.data.size());
  for (std::size_t i = 0; i < a.data.size(); ++i) ASSERT_EQ(a.data[i], b.data[i]) << "value " << i;
  EXPECT_EQ(a.mask, b.mask);
}

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

TEST(ExrIo, RoundTripThreeChannelsMaskAndAttributes) {
  const fs::path dir = testing::ScratchDir("exr_rgb");
  const fs::path path = dir / "map.exr";
  EnvImage image = Ramp(32, 64, 3);
  image.mask.assign(32 * 64, 1);
  for (int c = 0; c < 64; ++c) image.mask[31 * 64 + c] = 0;  // drop the nadir row
  image.mask[5] = 0;
  const std::map<std::string, std::string> attributes = {{"conventions", "1"},
                                                         {"lambda_s", "0.01"},
                                                         {"lambda_r", "0.0001"},
                                                         {"scene_hash", "0123abcd"},
                                                         {"kind", "differential"}};
  WriteEnvExr(path.string(), image, attributes);
  EXPECT_TRUE(fs::exists(path));
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));

  std::map<std::string, std::string> read_attributes;
  const EnvImage back = ReadExr(path.string(), &read_attributes);
  ExpectSame(image, back);
  EXPECT_EQ(read_attributes, attributes);
  fs::remove_all(dir);
}

TEST(ExrIo, RoundTripOneChannelWithoutMask) {
  const fs::path dir = testing::ScratchDir("exr_y");
  const fs::path path = dir / "luma.exr";
  const EnvImage image = Ramp(7, 13, 1);
  WriteEnvExr(path.string(), image, {});
  std::map<std::string, std::string> attributes = {{"stale", "x"}};
  const EnvImage back = ReadExr(path.string(), &attributes);
  ExpectSame(image, back);
  EXPECT_TRUE(back.mask.empty());
  EXPECT_TRUE(attributes.empty());
  fs::remove_all(dir);
}

TEST(ExrIo, OverwriteReplacesTheFile) {
  const fs::path dir = testing::ScratchDir("exr_overwrite");
  const fs::path path = dir / "map.exr";
  WriteEnvExr(path.string(), Ramp(4, 8, 3), {{"kind", "a"}});
  WriteEnvExr(path.string(), Ramp(2, 4, 1), {{"kind", "b"}});
  std::map<std::string, std::string> attributes;
  const EnvImage back = ReadExr(path.string(), &attributes);
  EXPECT_EQ(back.height, 2);
  EXPECT_EQ(back.channels, 1);
  EXPECT_EQ(attributes.at("kind"), "b");
  fs::remove_all(dir);
}

TEST(ExrIo, NonFiniteValuesSurviveTheRoundTrip) {
  const fs::path dir = testing::ScratchDir("exr_nan");
  const fs::path path = dir / "nan.exr";
  EnvImage image = Ramp(3, 3, 1);
  image.at(1, 1, 0) = std::numeric_limits<float>::quiet_NaN();
  image.at(2, 2, 0) = std::numeric_limits<float>::infinity();
  WriteEnvExr(path.string(), image, {});
  const EnvImage back = ReadExr(path.string());
  EXPECT_TRUE(std::isnan(back.at(1, 1, 0)));
  EXPECT_TRUE(std::isinf(back.at(2, 2, 0)));
  EXPECT_EQ(back.at(0, 1, 0), image.at(0, 1, 0));
  fs::remove_all(dir);
}

TEST(ExrIo, ReadFromMemoryMatchesReadFromFile) {
  const fs::path dir = testing::ScratchDir("exr_memory");
  const fs::path path = dir / "map.exr";
  EnvImage image = Ramp(16, 32, 3);
  image.mask.assign(16 * 32, 1);
  image.mask[17] = 0;
  WriteEnvExr(path.string(), image, {{"kind", "absolute"}});
  const std::vector<char> bytes = ReadBytes(path);
  std::map<std::string, std::string> attributes;
  const EnvImage back = ReadExrFromMemory(bytes.data(), bytes.size(), "in-memory map", &attributes);
  ExpectSame(image, back);
  EXPECT_EQ(attributes.at("kind"), "absolute");
  fs::remove_all(dir);
}

TEST(ExrIo, TruncatedFileIsAnErrorNamingTheFile) {
  const fs::path dir = testing::ScratchDir("exr_truncated");
  const fs::path path = dir / "map.exr";
  WriteEnvExr(path.string(), Ramp(64, 128, 3), {});
  const std::vector<char> bytes = ReadBytes(path);
  ASSERT_GT(bytes.size(), 1000u);
  for (const std::size_t keep : {bytes.size() / 2, bytes.size() - 10, std::size_t{40}, std::size_t{3}}) {
    const fs::path truncated = dir / ("truncated_" + std::to_string(keep) + ".exr");
    {
      std::ofstream out(truncated, std::ios::binary);
      out.write(bytes.data(), static_cast<std::streamsize>(keep));
    }
    const std::string error = ErrorOf([&] { ReadExr(truncated.string()); });
    EXPECT_NE(error.find(truncated.string()), std::string::npos) << "keep " << keep << ": '" << error << "'";
    const std::string memory_error =
        ErrorOf([&] { ReadExrFromMemory(bytes.data(), keep, "payload of park.exr.js"); });
    EXPECT_NE(memory_error.find("park.exr.js"), std::string::npos) << "keep " << keep << ": " << memory_error;
  }
  fs::remove_all(dir);
}

// A string attribute that claims 2^31 - 1 bytes in a file of a few hundred:
// OpenEXR would allocate and zero 2 GB before finding the file short (the
// frame fuzz target's slow inputs). Refused from the header walk, naming the
// attribute.
TEST(ExrIo, AttributeLongerThanTheFileIsRefusedBeforeOpenExrReadsIt) {
  const fs::path dir = testing::ScratchDir("exr_attribute_size");
  const fs::path good = dir / "good.exr";
  WriteEnvExr(good.string(), Ramp(4, 8, 3), {});
  const std::vector<char> bytes = ReadBytes(good);
  const fs::path bad = dir / "huge_attribute.exr";
  {
    std::ofstream out(bad, std::ios::binary);
    out.write(bytes.data(), 8);  // magic and version
    static const char kAttribute[] = "comments\0string\0\xff\xff\xff\x7f";  // size 2147483647
    out.write(kAttribute, sizeof(kAttribute) - 1);
    out.write(bytes.data() + 8, static_cast<std::streamsize>(bytes.size() - 8));
  }
  const std::string error = ErrorOf([&] { ReadExr(bad.string()); });
  EXPECT_NE(error.find("huge_attribute.exr"), std::string::npos) << error;
  EXPECT_NE(error.find("'comments' (string) states 2147483647 bytes"), std::string::npos) << error;
  EXPECT_NO_THROW(ReadExr(good.string()));
  // The same attribute behind a channel list whose stated size is one byte short: OpenEXR reads a chlist up
  // to its empty channel name, whatever its size says, so the walk must too (the fuzz target's second input).
  const fs::path hidden = dir / "hidden_attribute.exr";
  {
    std::ofstream out(hidden, std::ios::binary);
    out.write(bytes.data(), 8);
    static const char kChannels[] = "channels\0chlist\0\x12\0\0\0"  // states 18 bytes, holds 19
                                    "R\0\x02\0\0\0\0\0\0\0\x01\0\0\0\x01\0\0\0\0";
    out.write(kChannels, sizeof(kChannels) - 1);
    static const char kAttribute[] = "comments\0string\0\xff\xff\xff\x7f";
    out.write(kAttribute, sizeof(kAttribute) - 1);
    out.write(bytes.data() + 8, static_cast<std::streamsize>(bytes.size() - 8));
  }
  const std::string hidden_error = ErrorOf([&] { ReadExr(hidden.string()); });
  EXPECT_NE(hidden_error.find("'comments' (string) states 2147483647 bytes"), std::string::npos) << hidden_error;
  fs::remove_all(dir);
}

// An EXR held in memory (an asset package's payload, ReadExrFromMemory) gets
// the header walk a file gets: an attribute claiming 2^31 - 1 bytes and a
// data window of 100000 x 100000 are refused before OpenEXR allocates them,
// naming the payload.
TEST(ExrIo, InMemoryExrGetsTheHeaderChecksOfAFile) {
  const fs::path dir = testing::ScratchDir("exr_memory_header");
  const fs::path good = dir / "good.exr";
  WriteEnvExr(good.string(), Ramp(4, 8, 3), {});
  const std::vector<char> bytes = ReadBytes(good);
  EXPECT_NO_THROW(ReadExrFromMemory(bytes.data(), bytes.size(), "payload of park.exr.js"));

  std::string huge_attribute(bytes.data(), 8);  // magic and version
  static const char kAttribute[] = "comments\0string\0\xff\xff\xff\x7f";  // size 2147483647
  huge_attribute.append(kAttribute, sizeof(kAttribute) - 1);
  huge_attribute.append(bytes.data() + 8, bytes.size() - 8);
  const std::string error = ErrorOf(
      [&] { ReadExrFromMemory(huge_attribute.data(), huge_attribute.size(), "payload of park.exr.js"); });
  EXPECT_NE(error.find("'payload of park.exr.js'"), std::string::npos) << error;
  EXPECT_NE(error.find("'comments' (string) states 2147483647 bytes"), std::string::npos) << error;

  std::vector<char> huge_window = bytes;
  static const char kDataWindow[] = "dataWindow\0box2i\0\x10\0\0\0";  // then xmin, ymin, xmax, ymax (int32 LE)
  const auto at = std::search(huge_window.begin(), huge_window.end(), kDataWindow,
                              kDataWindow + sizeof(kDataWindow) - 1);
  ASSERT_NE(at, huge_window.end());
  const auto box = static_cast<std::size_t>(at - huge_window.begin()) + sizeof(kDataWindow) - 1;
  for (int i = 0; i < 16; ++i) huge_window[box + i] = 0;
  for (const std::size_t max : {box + 8, box + 12}) {  // 99999 = 0x1869F
    huge_window[max] = static_cast<char>(0x9F);
    huge_window[max + 1] = static_cast<char>(0x86);
    huge_window[max + 2] = 0x01;
  }
  const std::string window_error =
      ErrorOf([&] { ReadExrFromMemory(huge_window.data(), huge_window.size(), "payload of park.exr.js"); });
  EXPECT_NE(window_error.find("'payload of park.exr.js'"), std::string::npos) << window_error;
  EXPECT_NE(window_error.find("100000 x 100000 px, beyond the 16384 x 16384 px allowed"), std::string::npos)
      << window_error;
  fs::remove_all(dir);
}

TEST(ExrIo, GarbageAndMissingFilesAreErrors) {
  const fs::path dir = testing::ScratchDir("exr_garbage");
  const fs::path garbage = dir / "garbage.exr";
  {
    std::ofstream out(garbage);
    out << "this is not an EXR file at all, just text long enough to look like a header.";
  }
  EXPECT_NE(ErrorOf([&] { ReadExr(garbage.string()); }).find("garbage.exr"), std::string::npos);
  const fs::path missing = dir / "missing.exr";
  EXPECT_NE(ErrorOf([&] { ReadExr(missing.string()); }).find("missing.exr"), std::string::npos);
  EXPECT_NE(ErrorOf([&] { ReadExrFromMemory(nullptr, 0, "empty buffer"); }).find("empty buffer"),
            std::string::npos);
  fs::remove_all(dir);
}

TEST(ExrIo, BadImagesAndUnwritablePathsAreErrorsNamingThePath) {
  const fs::path dir = testing::ScratchDir("exr_bad");
  EnvImage two = EnvImage::Zeros(2, 2, 2);
  EXPECT_NE(ErrorOf([&] { WriteEnvExr((dir / "two.exr").string(), two, {}); }).find("two.exr"),
            std::string::npos);
  EnvImage short_data = EnvImage::Zeros(2, 2, 3);
  short_data.data.pop_back();
  EXPECT_NE(ErrorOf([&] { WriteEnvExr((dir / "short.exr").string(), short_data, {}); }).find("short.exr"),
            std::string::npos);
  EnvImage bad_mask = EnvImage::Zeros(2, 2, 1);
  bad_mask.mask.assign(3, 1);
  EXPECT_NE(ErrorOf([&] { WriteEnvExr((dir / "mask.exr").string(), bad_mask, {}); }).find("mask.exr"),
            std::string::npos);
  const std::string nowhere = (dir / "no_such_dir" / "map.exr").string();
  EXPECT_NE(ErrorOf([&] { WriteEnvExr(nowhere, EnvImage::Zeros(2, 2, 1), {}); }).find(nowhere),
            std::string::npos);
  EXPECT_FALSE(fs::exists(dir / "two.exr"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace umbra
