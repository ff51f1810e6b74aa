#include "io/hash.h"
#include "io/matrix_cache.h"

#include <algorithm>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "tests/support/test_support.h"

namespace umbra {
namespace {
namespace fs = std::filesystem;

// Entries that bfloat16 holds exactly.
Bf16Matrix Sample() {
  Eigen::MatrixXf m(7, 5);
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i) m(i, j) = 0.25f * static_cast<float>(i) - static_cast<float>(j);
  return Bf16Matrix(m);
}

TEST(MatrixCache, RoundTrip) {
  const fs::path path = testing::ScratchDir("matrix_cache") / "m.umbracache";
  WriteMatrixCache(path.string(), 42, Sample());
  Bf16Matrix back;
  std::string why;
  ASSERT_TRUE(ReadMatrixCache(path.string(), 42, 7, 5, &back, &why)) << why;
  EXPECT_TRUE(back == Sample());
  EXPECT_EQ(back(6, 4), 1.5f - 4.0f);
}

// Another key or shape, a flipped byte, a short file: refused with a
// reason, the caller recomputes; never a wrong matrix.
TEST(MatrixCache, RefusesWhatDoesNotMatch) {
  const fs::path dir = testing::ScratchDir("matrix_cache_bad");
  const fs::path path = dir / "m.umbracache";
  WriteMatrixCache(path.string(), 42, Sample());
  Bf16Matrix back;
  std::string why;
  EXPECT_FALSE(ReadMatrixCache(path.string(), 43, 7, 5, &back, &why));
  EXPECT_NE(why.find("another model"), std::string::npos) << why;
  EXPECT_FALSE(ReadMatrixCache(path.string(), 42, 5, 7, &back, &why));
  EXPECT_FALSE(ReadMatrixCache((dir / "missing").string(), 42, 7, 5, &back, &why));
  EXPECT_EQ(back.size(), 0);

  const auto size = fs::file_size(path);
  for (std::uintmax_t at : {std::uintmax_t{50}, size - 3}) {  // an entry, the checksum
    WriteMatrixCache(path.string(), 42, Sample());
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(static_cast<std::streamoff>(at));
    char c = 0;
    f.read(&c, 1);
    c ^= 0x10;
    f.seekp(static_cast<std::streamoff>(at));
    f.write(&c, 1);
    f.close();
    EXPECT_FALSE(ReadMatrixCache(path.string(), 42, 7, 5, &back, &why)) << "byte " << at;
    EXPECT_NE(why.find("corrupt"), std::string::npos) << why;
  }
  WriteMatrixCache(path.string(), 42, Sample());
  fs::resize_file(path, size - 1);
  EXPECT_FALSE(ReadMatrixCache(path.string(), 42, 7, 5, &back, &why));
  EXPECT_NE(why.find("truncated"), std::string::npos) << why;
  EXPECT_EQ(back.size(), 0);

  // A version-1 file (float32 entries, before bfloat16) is refused, not misread.
  WriteMatrixCache(path.string(), 42, Sample());
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(8);
    const std::uint32_t v1 = 1;
    f.write(reinterpret_cast<const char*>(&v1), 4);
  }
  EXPECT_FALSE(ReadMatrixCache(path.string(), 42, 7, 5, &back, &why));
  EXPECT_NE(why.find("version"), std::string::npos) << why;
}

TEST(FastHash64, EveryByteMatters) {
  std::vector<unsigned char> bytes(103, 7);
  const std::uint64_t h = FastHash64(bytes.data(), bytes.size());
  for (size_t i = 0; i < bytes.size(); ++i) {
    bytes[i] ^= 1;
    EXPECT_NE(FastHash64(bytes.data(), bytes.size()), h) << "byte " << i;
    bytes[i] ^= 1;
  }
  EXPECT_NE(FastHash64(bytes.data(), bytes.size() - 1), h);
}

// Fed in pieces (the model file's fields), the same digest as in one go.
TEST(FastHash64, PiecesGiveTheSameDigest) {
  std::vector<unsigned char> bytes(1000);
  for (size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<unsigned char>(i * 7 + 3);
  const std::uint64_t whole = FastHash64(bytes.data(), bytes.size());
  for (size_t piece : {1, 3, 8, 31, 32, 33, 100, 999}) {
    FastHasher hasher;
    for (size_t i = 0; i < bytes.size(); i += piece) hasher.Feed(bytes.data() + i, std::min(piece, bytes.size() - i));
    EXPECT_EQ(hasher.Digest(), whole) << "pieces of " << piece;
  }
}

}  // namespace
}  // namespace umbra
