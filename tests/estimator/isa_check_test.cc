// The start-up ISA check (estimator/isa_check.h): which extensions it reports
// missing, and that this test binary (built like umbra and umbrad) got past it.
#include "estimator/isa_check.h"

#include <gtest/gtest.h>

#include <cstring>
#include <string>

namespace umbra {
namespace {

bool OnlyAvx2(const char* name) { return std::strcmp(name, "avx2") == 0; }
bool Nothing(const char*) { return false; }
bool Everything(const char*) { return true; }

TEST(IsaCheck, ListsEveryMissingExtensionInOrder) {
  char missing[64];
  EXPECT_FALSE(AllIsaExtensionsPresent("avx2,fma,avx512f", &OnlyAvx2, missing, sizeof missing));
  EXPECT_STREQ(missing, "fma,avx512f");
  EXPECT_FALSE(AllIsaExtensionsPresent("avx2,fma", &Nothing, missing, sizeof missing));
  EXPECT_STREQ(missing, "avx2,fma");
}

TEST(IsaCheck, PortableBuildOrCapableCpuPasses) {
  char missing[64] = "stale";
  EXPECT_TRUE(AllIsaExtensionsPresent("", &Nothing, missing, sizeof missing));
  EXPECT_STREQ(missing, "");
  EXPECT_TRUE(AllIsaExtensionsPresent("avx2,fma,avx512f", &Everything, missing, sizeof missing));
  EXPECT_STREQ(missing, "");
}

TEST(IsaCheck, TruncatesALongListInsteadOfOverflowing) {
  char missing[8];
  EXPECT_FALSE(AllIsaExtensionsPresent("avx2,fma,avx512f", &Nothing, missing, sizeof missing));
  EXPECT_EQ(std::string(missing), "avx2,fm");
}

TEST(IsaCheck, CpuSupportsKnowsOnlyTheCheckedNames) {
  EXPECT_FALSE(CpuSupports("sse9"));
  // The binary got here, so the CPU runs what it was compiled for.
  char missing[64];
  EXPECT_TRUE(AllIsaExtensionsPresent(BuildIsaExtensions(), &CpuSupports, missing, sizeof missing)) << missing;
}

}  // namespace
}  // namespace umbra
