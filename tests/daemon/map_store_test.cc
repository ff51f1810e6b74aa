// umbrad's map retention (daemon/outputs.h: MapStore): deletes only its own
// files, oldest first, across restarts.
#include "tests/daemon/outputs_test_support.h"

#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/support/test_support.h"

namespace umbra {
namespace {

using namespace outputs_test;  // the shared helpers and fixtures' vocabulary
using testing::ReadText;

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// ---------------------------------------------------------------------------
// MapStore
// ---------------------------------------------------------------------------

class MapStoreTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("outputs_maps"); }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path Write(const std::string& name, std::size_t bytes) {
    const fs::path p = dir_ / name;
    fs::create_directories(p.parent_path());
    WriteBytes(p, bytes);
    return p;
  }
  fs::path dir_;
};

TEST_F(MapStoreTest, MaxFilesDeletesOldestOwnOnly) {
  const fs::path foreign = Write("foreign.exr", 10);  // same directory, same extension, not ours
  MapStore store(dir_.string(), {.max_files = 3, .max_bytes = 1LL << 30});
  for (int i = 0; i < 5; ++i) store.Add(Write("diff_" + std::to_string(i) + ".exr", 10).string());
  EXPECT_EQ(store.files(), 3);
  EXPECT_EQ(store.bytes(), 30);
  EXPECT_EQ(store.deleted(), 2);
  EXPECT_FALSE(fs::exists(dir_ / "diff_0.exr"));
  EXPECT_FALSE(fs::exists(dir_ / "diff_1.exr"));
  for (int i = 2; i < 5; ++i) EXPECT_TRUE(fs::exists(dir_ / ("diff_" + std::to_string(i) + ".exr")));
  EXPECT_TRUE(fs::exists(foreign));
  EXPECT_TRUE(fs::exists(dir_ / MapStore::kManifestName));
}

TEST_F(MapStoreTest, MaxBytesDeletesOldestAndKeepsNewest) {
  const fs::path foreign = Write("notes.txt", 5000);
  MapStore store(dir_.string(), {.max_files = 100, .max_bytes = 250});
  store.Add(Write("a/0.png", 100).string());  // subdirectories are fine
  store.Add(Write("a/1.png", 100).string());
  EXPECT_EQ(store.deleted(), 0);
  store.Add(Write("a/2.png", 100).string());
  EXPECT_EQ(store.files(), 2);
  EXPECT_EQ(store.bytes(), 200);
  EXPECT_FALSE(fs::exists(dir_ / "a/0.png"));
  // A single file over the budget: the older ones go, the newest stays.
  store.Add(Write("a/3.png", 400).string());
  EXPECT_EQ(store.files(), 1);
  EXPECT_TRUE(fs::exists(dir_ / "a/3.png"));
  EXPECT_EQ(store.deleted(), 3);
  EXPECT_TRUE(fs::exists(foreign));
}

TEST_F(MapStoreTest, SurvivesRestartViaManifest) {
  const fs::path foreign = Write("foreign.exr", 10);
  {
    MapStore store(dir_.string(), {.max_files = 3, .max_bytes = 1LL << 30});
    for (int i = 0; i < 3; ++i) store.Add(Write(std::to_string(i) + " with space.exr", 10).string());
  }
  // A file the user removed by hand is simply forgotten.
  fs::remove(dir_ / "1 with space.exr");
  {
    MapStore store(dir_.string(), {.max_files = 3, .max_bytes = 1LL << 30});
    EXPECT_EQ(store.files(), 2);
    EXPECT_EQ(store.bytes(), 20);
    store.Add(Write("3 with space.exr", 10).string());
    store.Add(Write("4 with space.exr", 10).string());  // the oldest from the last run goes
    EXPECT_EQ(store.files(), 3);
    EXPECT_EQ(store.deleted(), 1);
    EXPECT_FALSE(fs::exists(dir_ / "0 with space.exr"));
    EXPECT_TRUE(fs::exists(dir_ / "2 with space.exr"));
  }
  // Tighter limits at the next start are applied at once.
  {
    MapStore store(dir_.string(), {.max_files = 1, .max_bytes = 1LL << 30});
    EXPECT_EQ(store.files(), 1);
    EXPECT_EQ(store.deleted(), 2);
    EXPECT_TRUE(fs::exists(dir_ / "4 with space.exr"));
  }
  EXPECT_TRUE(fs::exists(foreign));
}

TEST_F(MapStoreTest, NeverDeletesWhatItDoesNotKnow) {
  const fs::path outside_dir = testing::ScratchDir("outputs_maps_outside");
  const fs::path outside = outside_dir / "precious.exr";
  WriteBytes(outside, 10);
  const fs::path maps = dir_ / "maps";
  fs::create_directories(maps);
  WriteBytes(maps / "changed.exr", 10);
  WriteBytes(maps / "ours.exr", 10);
  // A hand-edited or corrupt manifest: paths escaping the directory, an
  // absolute path, garbage, and a file whose size no longer matches.
  {
    std::ofstream manifest(maps / MapStore::kManifestName);
    manifest << "# umbrad manifest v1\n"
             << "10 ../../" << outside_dir.filename().string() << "/precious.exr\n"
             << "10 " << outside.string() << "\n"
             << "garbage line\n"
             << "-5 x.exr\n"
             << "999 changed.exr\n"
             << "10 ours.exr\n";
  }
  fs::create_symlink(outside, maps / "link.exr");
  MapStore store(maps.string(), {.max_files = 1, .max_bytes = 1LL << 30});
  EXPECT_EQ(store.files(), 1);  // ours.exr only
  // Refused: outside the directory, the manifest itself, missing files, symlinks.
  store.Add(outside.string());
  store.Add((maps / MapStore::kManifestName).string());
  store.Add((maps / "missing.exr").string());
  store.Add((maps / "link.exr").string());
  EXPECT_EQ(store.files(), 1);
  WriteBytes(maps / "new.exr", 10);
  store.Add((maps / "new.exr").string());
  EXPECT_EQ(store.files(), 1);
  EXPECT_EQ(store.deleted(), 1);
  EXPECT_FALSE(fs::exists(maps / "ours.exr"));
  EXPECT_TRUE(fs::exists(outside));
  EXPECT_TRUE(fs::exists(maps / "changed.exr"));
  EXPECT_TRUE(fs::is_symlink(maps / "link.exr"));
  // The manifest was rewritten with only what is managed now.
  const std::string manifest = ReadText(maps / MapStore::kManifestName);
  EXPECT_NE(manifest.find("10 new.exr\n"), std::string::npos) << manifest;
  EXPECT_EQ(manifest.find("precious"), std::string::npos) << manifest;
  EXPECT_EQ(manifest.find("changed"), std::string::npos) << manifest;
  fs::remove_all(outside_dir);
}

TEST_F(MapStoreTest, BadOptionsThrow) {
  EXPECT_THROW(MapStore(dir_.string(), {.max_files = 0, .max_bytes = 1}), std::invalid_argument);
  EXPECT_THROW(MapStore(dir_.string(), {.max_files = 1, .max_bytes = -1}), std::invalid_argument);
}

}  // namespace
}  // namespace umbra
