// The daemon's albedo refresh (daemon/pipeline/albedo_refresh.h): which
// frames it samples, the ring of different lightings, and umbrad end to end
// on a small version of the albedo evaluation scene (the bunny at 0.6 on the
// patched, striped ground texture), path-traced under three HDRIs with
// independent seeds and played as a looped recording whose sky changes every
// 12 frames (a change of the light: the reference is rebuilt): the refresh must sample event-free frames only, save a model
// whose albedo is closer to the truth than a uniform one, and restart the
// camera on it; a scene that is not white is refused at start.
#include "daemon/pipeline/albedo_refresh.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "io/model_file.h"
#include "tests/daemon/monitoring_test_support.h"
#include "tests/support/albedo_scene.h"
#include "tests/support/test_support.h"
#include "tests/support/umbra_cli.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;
using testing::UmbraCaptured;

// ------------------------------------------------------------ the sampler

TEST(RefreshSampler, SamplesOnlyAfterQuietFramesAndAtTheInterval) {
  RefreshSampler s(/*quiet_frames=*/3, /*sample_every_s=*/1.0);
  double t = 0;
  auto observe = [&](bool busy) {
    t += 0.1;
    return s.Observe(t, busy);
  };
  EXPECT_FALSE(observe(false));
  EXPECT_FALSE(observe(false));
  EXPECT_TRUE(observe(false));  // the third quiet frame
  s.Sampled(t);
  for (int i = 0; i < 9; ++i) EXPECT_FALSE(observe(false)) << i;  // 0.9 s after the sample
  EXPECT_TRUE(observe(false));                                     // 1.0 s
  // A busy frame (an event, a blob) starts the quiet count again.
  EXPECT_FALSE(observe(true));
  EXPECT_FALSE(observe(false));
  EXPECT_FALSE(observe(false));
  EXPECT_TRUE(observe(false));
  EXPECT_TRUE(s.quiet());
  EXPECT_FALSE(observe(true));
  EXPECT_FALSE(s.quiet());
}

TEST(RefreshSampler, ASourceThatStartsOverIsMeasuredFromThere) {
  RefreshSampler s(1, 10.0);
  ASSERT_TRUE(s.Observe(50.0, false));
  s.Sampled(50.0);
  EXPECT_FALSE(s.Observe(55.0, false));
  EXPECT_TRUE(s.Observe(0.0, false));  // time went back: not 10 s of waiting from 50
}

// --------------------------------------------------------------- the ring

AlbedoFrame Frame(float value) { return AlbedoFrame{Eigen::MatrixXf::Constant(4, 1, value), {}}; }

TEST(LightingRing, FillsThenSwapsOnlyForMoreDiversity) {
  LightingRing ring(2);
  const Eigen::VectorXd a = Eigen::Vector4d(1, 0, 0, 0), b = Eigen::Vector4d(1, 1, 0, 0),
                        c = Eigen::Vector4d(0, 0, 1, 0);
  EXPECT_TRUE(ring.Offer(Frame(1), a, 10));
  EXPECT_TRUE(ring.Offer(Frame(2), 2.0 * a, 11));  // room: kept, but it adds no lighting
  EXPECT_NEAR(ring.diversity(), 0, 1e-12);
  EXPECT_FALSE(ring.Offer(Frame(3), 3.0 * a, 12));  // full, and proportional: nothing to gain
  EXPECT_TRUE(ring.Offer(Frame(4), b, 13));         // replaces one of the two a's
  const double with_b = ring.diversity();
  EXPECT_GT(with_b, 0.3);
  EXPECT_TRUE(ring.Offer(Frame(5), c, 14));  // orthogonal to a: more diverse still
  EXPECT_GT(ring.diversity(), with_b);
  EXPECT_NEAR(ring.diversity(), 1.0, 1e-9);
  EXPECT_FALSE(ring.Offer(Frame(6), b, 15));
  EXPECT_FALSE(ring.Offer(Frame(7), Eigen::Vector4d::Zero(), 16));  // no shading at all
  EXPECT_EQ(ring.size(), 2);
  std::set<long> kept(ring.indices().begin(), ring.indices().end());
  EXPECT_TRUE(kept.count(14));
  EXPECT_EQ(ring.frames().size(), 2u);
}

TEST(AlbedoRefreshJson, IsOneObjectWithNullsForWhatIsNotKnown) {
  AlbedoRefreshReport r;
  r.wall_time = 1.5;
  r.frames = {3, 9};
  r.residual_before = 0.25;
  r.residual_after = std::nan("");
  r.error = "bad \"model\"\n";
  EXPECT_EQ(AlbedoRefreshJson(r),
            "{\"wall_time\": 1.500, \"frames\": [3,9], \"diversity\": 0, \"residual_before\": 0.25, "
            "\"residual_after\": null, \"accepted\": false, \"iterations\": 0, \"mean_albedo\": 0, \"seconds\": 0, "
            "\"error\": \"bad \\\"model\\\"\\n\"}");
}

// --------------------------------------------------------- umbrad end to end

// The scene is testing::SmallAlbedoScene.
constexpr int kSkies = 3, kSeeds = 4, kBlock = 12;
constexpr const char* kHdris[kSkies] = {"park", "sunset", "city"};
constexpr const char* kExposures[kSkies] = {"0.5", "0.6", "0.5"};  // every frame below the clip level

class AlbedoRefreshDaemon : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    std::string reason;
    const fs::path bunny = testing::AssetPath("bunny.ply", &reason);
    std::vector<fs::path> hdris;
    for (const char* h : kHdris) hdris.push_back(testing::AssetPath(std::string("hdri/") + h + ".exr", &reason));
    skip_reason_ = reason;
    for (const fs::path& h : hdris)
      if (h.empty()) return;
    if (bunny.empty()) return;
    dir_ = testing::ScratchDir("albedo_refresh");
    const fs::path texture = testing::SourceDir() / "scenes/eval/albedo/ground_albedo.png";
    std::ofstream(dir_ / "white.yaml") << testing::SmallAlbedoScene(bunny, texture, true);
    std::ofstream(dir_ / "true.yaml") << testing::SmallAlbedoScene(bunny, texture, false);
    for (const char* kind : {"white", "true"}) {
      const auto [code, text] = UmbraCaptured({"build", (dir_ / (std::string(kind) + ".yaml")).string(), "-o",
                                               (dir_ / (std::string(kind) + ".model")).string(), "-q"});
      if (code != 0) setup_error_ += text;
    }
    // kSeeds independent renders of each sky, then the recording: the sky
    // changes every kBlock frames, each frame a different render.
    const fs::path renders = dir_ / "renders", recording = dir_ / "recording";
    fs::create_directories(renders);
    fs::create_directories(recording);
    for (int k = 0; k < kSkies; ++k)
      for (int s = 0; s < kSeeds; ++s) {
        const fs::path frame = renders / ("sky" + std::to_string(k) + "_" + std::to_string(s) + ".exr");
        const auto [code, text] =
            UmbraCaptured({"render", (dir_ / "true.yaml").string(), "--env", hdris[k].string(), "-o", frame.string(),
                           "--linear", "--spp", "32", "--max-bounces", "2", "--exposure", kExposures[k], "--seed",
                           std::to_string(100 + 10 * k + s), "-q"});
        if (code != 0) setup_error_ += text;
      }
    const int count = kSkies * kBlock;
    for (int i = 0; i < count; ++i) {
      const int k = i / kBlock, s = i % kSeeds;
      char name[32];
      std::snprintf(name, sizeof(name), "frame_%05d.exr", i);
      fs::copy_file(renders / ("sky" + std::to_string(k) + "_" + std::to_string(s) + ".exr"), recording / name,
                    fs::copy_options::overwrite_existing);
    }
    std::ofstream(recording / "recording.yaml") << "fps: 20\nframes: {pattern: \"frame_%05d.exr\", count: " << count
                                                << "}\nencoding: linear\nbit_depth: 32\n";
  }
  static void TearDownTestSuite() {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  void SetUp() override {
    if (dir_.empty()) {
      if (!skip_reason_.empty()) GTEST_SKIP() << skip_reason_;
      FAIL() << "assets missing (see above)";
    }
    ASSERT_TRUE(setup_error_.empty()) << setup_error_;
  }

  // A config for one camera on the looped recording; `scene` white or true.
  static fs::path Config(const std::string& name, const std::string& scene) {
    const fs::path state = dir_ / ("state_" + name), config = dir_ / ("umbrad_" + name + ".yaml");
    std::ofstream(config) << "state_dir: " << state.string() << "\n"
                          << "cameras:\n  - name: cam\n    scene: " << (dir_ / (scene + ".yaml")).string()
                          << "\n    model: " << (dir_ / (scene + ".model")).string()
                          << "\n    source: " << (dir_ / "recording").string()
                          << "\n    realtime: true\n    loop: true\n"
                             "    reference: {policy: lag, lag_frames: 1, frames: 3}\n"
                             "    filter: {kind: none}\n"
                             "    maps: {write: none}\n"
                             "    albedo: {refresh: true, frames: 3, sample_every_s: 0.5, quiet_frames: 3,\n"
                             "             min_diversity: 0.02, every_s: 3600, iterations: 3}\n";
    return config;
  }

  static inline fs::path dir_;
  static inline std::string skip_reason_, setup_error_;
};

// Frames (stream indices) of each occluder event, from its start to its end line.
std::vector<std::pair<long, long>> EventSpans(const fs::path& events) {
  std::map<long, std::pair<long, long>> spans;
  std::ifstream in(events);
  std::string line;
  const std::regex id(R"("id": ?(\d+))"), frame(R"("frame": ?(\d+))");
  while (std::getline(in, line)) {
    std::smatch m, f;
    if (!std::regex_search(line, m, id) || !std::regex_search(line, f, frame)) continue;
    const long i = std::stol(m[1]), n = std::stol(f[1]);
    auto [it, inserted] = spans.emplace(i, std::make_pair(n, n));
    if (!inserted) it->second.second = std::max(it->second.second, n);
  }
  std::vector<std::pair<long, long>> out;
  for (const auto& [i, span] : spans) out.push_back(span);
  return out;
}

TEST_F(AlbedoRefreshDaemon, RefreshesFromEventFreeFramesAndRestartsOnTheBetterModel) {
  const fs::path config = Config("white", "white"), state = dir_ / "state_white", log = dir_ / "white.log";
  const pid_t pid = testing::SpawnProcess({testing::UmbradBinary().string(), "--config", config.string()}, log);
  ASSERT_GT(pid, 0);
  const bool restarted = testing::WaitFor(
      [&] {
        const std::string text = testing::ReadText(log);
        return (text.find("restarted on its refreshed albedo model") != std::string::npos &&
                text.find("loading the refreshed albedo model") != std::string::npos) ||
               text.find("exiting with") != std::string::npos;
      },
      120);
  // A few frames on the new model, then a clean stop.
  const bool running_again = restarted && testing::WaitFor(
                                              [&] {
                                                const std::string text = testing::ReadText(log);
                                                const auto at = text.find("restarted on its refreshed albedo model");
                                                return text.find("reference ready", at) != std::string::npos;
                                              },
                                              60);
  testing::StopProcess(pid, 30);
  const std::string text = testing::ReadText(log);
  {
    std::stringstream lines(text);
    for (std::string line; std::getline(lines, line);)
      if (line.find("albedo") != std::string::npos && line.find("effective") == std::string::npos &&
          line.find("    albedo: {") == std::string::npos)
        std::printf("%s\n", line.c_str());
  }
  ASSERT_TRUE(restarted && text.find("restarted on its refreshed albedo model") != std::string::npos) << text;
  EXPECT_TRUE(running_again) << text;
  EXPECT_THAT(text, HasSubstr("albedo refresh started on 3 frames"));
  EXPECT_THAT(text, Not(HasSubstr("albedo refresh failed")));

  // One refresh (every_s is an hour), kept, its residual lower.
  std::ifstream jsonl(state / "cam/albedo/refresh.jsonl");
  std::vector<std::string> lines;
  for (std::string line; std::getline(jsonl, line);)
    if (!line.empty()) lines.push_back(line);
  ASSERT_EQ(lines.size(), 1u) << text;
  EXPECT_THAT(lines[0], HasSubstr("\"accepted\": true"));
  EXPECT_THAT(lines[0], HasSubstr("\"error\": null"));
  std::smatch m;
  ASSERT_TRUE(std::regex_search(lines[0], m,
                                std::regex(R"("residual_before": ([0-9.e+-]+), "residual_after": ([0-9.e+-]+))")))
      << lines[0];
  EXPECT_LT(std::stod(m[2]), 0.99 * std::stod(m[1])) << lines[0];
  EXPECT_TRUE(fs::exists(state / "cam/albedo/albedo.exr"));
  EXPECT_TRUE(fs::exists(state / "cam/albedo/albedo.png"));

  // Sampled frames never lie within an event (nor within quiet_frames after one).
  ASSERT_TRUE(std::regex_search(lines[0], m, std::regex(R"("frames": \[([0-9,]*)\])"))) << lines[0];
  std::vector<long> sampled;
  std::stringstream list(m[1].str());
  for (std::string item; std::getline(list, item, ',');) sampled.push_back(std::stol(item));
  ASSERT_EQ(sampled.size(), 3u);
  for (const auto& [first, last] : EventSpans(state / "cam/events.jsonl"))
    for (long f : sampled) EXPECT_FALSE(f >= first && f <= last + 3) << "frame " << f << " in event " << first << ".." << last;
  // They are of the three skies (the ring keeps different lightings).
  std::set<long> skies;
  for (long f : sampled) skies.insert((f % (kSkies * kBlock)) / kBlock);
  EXPECT_EQ(skies.size(), 3u) << lines[0];

  // The saved model's albedo is closer to the true one than a uniform albedo.
  const Model white = LoadModel((dir_ / "white.model").string());
  const Model truth = LoadModel((dir_ / "true.model").string());
  const Model refreshed = LoadModel((state / "cam/albedo/albedo.model").string());
  EXPECT_EQ(refreshed.scene_hash, white.scene_hash + "+albedo");
  const Eigen::VectorXd true_albedo = RowAlbedoRatio(white, truth), estimate = RowAlbedoRatio(white, refreshed);
  const double error = RelativeRmsAfterScale(estimate, true_albedo, {});
  const double uniform = RelativeRmsAfterScale(Eigen::VectorXd::Ones(true_albedo.size()), true_albedo, {});
  std::printf("refreshed albedo relative RMS %.4f, uniform %.4f\n", error, uniform);
  EXPECT_LT(error, 0.6 * uniform);
}

TEST_F(AlbedoRefreshDaemon, ASceneThatIsNotWhiteIsRefusedNamingItsSurfaces) {
  const fs::path config = Config("true", "true"), log = dir_ / "true.log";
  const pid_t pid = testing::SpawnProcess({testing::UmbradBinary().string(), "--config", config.string()}, log);
  ASSERT_GT(pid, 0);
  const int rc = testing::WaitExit(pid, 60);
  const std::string text = testing::ReadText(log);
  EXPECT_NE(rc, 0) << text;
  EXPECT_NE(rc, -1) << text;
  EXPECT_THAT(text, HasSubstr("albedo.refresh needs a scene with one uniform albedo on every surface"));
  EXPECT_THAT(text, HasSubstr("surfaces ground (a texture) of"));
}

}  // namespace
}  // namespace umbra
