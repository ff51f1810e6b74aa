// Whole-file writes (io/atomic_file.h): only regular files are replaced,
// nothing planted next to the target is followed, no directory is created.
#include "io/atomic_file.h"

#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/support/test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;
using testing::ReadText;

class AtomicFileTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("atomic_file"); }
  void TearDown() override { fs::remove_all(dir_); }
  // The message of the error WriteFileAtomically throws for `path`, or "" if it wrote.
  static std::string ErrorWriting(const fs::path& path, const std::string& text = "new\n") {
    try {
      WriteFileAtomically(path.string(), text.data(), text.size());
    } catch (const std::runtime_error& e) {
      return e.what();
    }
    return "";
  }
  fs::path dir_;
};

// Four cameras forming the same cache file at once: each writer used to
// remove the others' PATH.tmp as stale, and their renames failed ("cannot
// rename ... .tmp"). Concurrent writers of one path now take turns: every
// write succeeds and the file is one writer's bytes, whole.
TEST_F(AtomicFileTest, ConcurrentWritersOfOnePathAllSucceed) {
  const fs::path path = dir_ / "shared.bin";
  constexpr int kThreads = 4, kWrites = 40;
  std::vector<std::string> errors(kThreads);
  std::vector<std::thread> writers;
  for (int t = 0; t < kThreads; ++t)
    writers.emplace_back([&, t] {
      const std::string bytes(256 * 1024, static_cast<char>('a' + t));
      for (int k = 0; k < kWrites && errors[t].empty(); ++k) errors[t] = ErrorWriting(path, bytes);
    });
  for (std::thread& w : writers) w.join();
  for (int t = 0; t < kThreads; ++t) EXPECT_EQ(errors[t], "") << "writer " << t;
  const std::string text = ReadText(path);
  ASSERT_EQ(text.size(), 256u * 1024u);
  EXPECT_EQ(text.find_first_not_of(text[0]), std::string::npos) << "a mixed file";
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
}

TEST_F(AtomicFileTest, ReplacesARegularFileWhole) {
  const fs::path path = dir_ / "out.txt";
  std::ofstream(path) << "old\n";
  EXPECT_EQ(ErrorWriting(path, "new contents\n"), "");
  EXPECT_EQ(ReadText(path), "new contents\n");
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
}

TEST_F(AtomicFileTest, RefusesADirectoryNamingIt) {
  const fs::path path = dir_ / "out";
  fs::create_directories(path);
  const std::string error = ErrorWriting(path);
  EXPECT_NE(error.find(path.string()), std::string::npos) << error;
  EXPECT_NE(error.find("a directory, not a regular file"), std::string::npos) << error;
  EXPECT_TRUE(fs::is_directory(path));
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
}

TEST_F(AtomicFileTest, RefusesAFifoAndLeavesIt) {
  const fs::path path = dir_ / "out.fifo";
  ASSERT_EQ(::mkfifo(path.c_str(), 0644), 0);
  const std::string error = ErrorWriting(path);
  EXPECT_NE(error.find(path.string()), std::string::npos) << error;
  EXPECT_NE(error.find("FIFO"), std::string::npos) << error;
  EXPECT_TRUE(fs::is_fifo(fs::symlink_status(path)));
}

TEST_F(AtomicFileTest, RefusesASymlinkToADevice) {
  if (!fs::exists("/dev/null")) GTEST_SKIP() << "skipped: no /dev/null";
  const fs::path path = dir_ / "out.exr";
  fs::create_symlink("/dev/null", path);
  const std::string error = ErrorWriting(path);
  EXPECT_NE(error.find(path.string()), std::string::npos) << error;
  EXPECT_NE(error.find("character device"), std::string::npos) << error;
  EXPECT_TRUE(fs::is_symlink(path)) << "the link was replaced";
}

TEST_F(AtomicFileTest, APlantedTempSymlinkIsNotFollowed) {
  const fs::path victim = dir_ / "victim.txt";
  std::ofstream(victim) << "keep me\n";
  const fs::path path = dir_ / "out.txt";
  fs::create_symlink(victim, path.string() + ".tmp");
  EXPECT_EQ(ErrorWriting(path, "new\n"), "");
  EXPECT_EQ(ReadText(victim), "keep me\n");
  EXPECT_EQ(ReadText(path), "new\n");
  EXPECT_FALSE(fs::exists(fs::symlink_status(path.string() + ".tmp")));
}

TEST_F(AtomicFileTest, NeverCreatesTheParentDirectory) {
  const fs::path path = dir_ / "nonexistent" / "x.model";
  const std::string error = ErrorWriting(path);
  EXPECT_NE(error.find(path.string()), std::string::npos) << error;
  EXPECT_FALSE(fs::exists(dir_ / "nonexistent"));
}

}  // namespace
}  // namespace umbra
