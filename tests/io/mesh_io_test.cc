#include <gtest/gtest.h>
TEST(Placeholder, NotWrittenYet) { GTEST_FAIL() << "test file not written yet"; }
