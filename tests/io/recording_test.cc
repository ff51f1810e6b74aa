// io/recording.h: recording.yaml round trip and strictness, plain numbered
// directories, videos, and the errors a bad recording gets (each naming the
// file).
#include "io/recording.h"

#include <filesystem>
#include <fstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <spdlog/fmt/fmt.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "io/scene_file.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class Recording : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("recording"); }
  void TearDown() override { fs::remove_all(dir_); }

  void WritePng(const fs::path& path, int width, int height, int value) {
    cv::Mat image(height, width, CV_16UC3, cv::Scalar(value, value, value));
    ASSERT_TRUE(cv::imwrite(path.string(), image));
  }
  RecordingInfo Sample() const {
    RecordingInfo info;
    info.fps = 25;
    info.start_time = "2026-06-01T12:00:00Z";
    info.frame_pattern = "frame_%05d.png";
    info.frame_count = 3;
    info.encoding = Encoding::kGamma;
    info.gamma = 2.4;
    info.bit_depth = 16;
    info.scene = "../scene.yaml";
    info.ground_truth.per_frame = "truth/frame_%05d.yaml";
    info.ground_truth.diff_pattern = "truth/diff_%05d.exr";
    info.generator_yaml = "tool: test\nspec: {kind: static, frames: 3}\n";
    return info;
  }

  fs::path dir_;
};

TEST(FramePattern, FormatsAndRejectsBadPatterns) {
  EXPECT_EQ(FormatFramePattern("frame_%05d.png", 12), "frame_00012.png");
  EXPECT_EQ(FormatFramePattern("f%d_100%%.exr", 7), "f7_100%.exr");
  EXPECT_THROW(FormatFramePattern("frame.png", 1), std::invalid_argument);
  EXPECT_THROW(FormatFramePattern("%d_%d.png", 1), std::invalid_argument);
  EXPECT_THROW(FormatFramePattern("%s.png", 1), std::invalid_argument);
}

TEST_F(Recording, YamlRoundTripAndReading) {
  const RecordingInfo written = Sample();
  WriteRecordingYaml((dir_ / "recording.yaml").string(), written);
  for (int i = 0; i < 3; ++i) WritePng(dir_ / FormatFramePattern(written.frame_pattern, i), 8, 6, 1000 * (i + 1));
  RecordingReader reader = RecordingReader::Open(dir_.string());
  const RecordingInfo& info = reader.info();
  EXPECT_EQ(info.source, RecordingInfo::Source::kRecording);
  EXPECT_DOUBLE_EQ(reader.fps(), 25);
  EXPECT_EQ(reader.frame_count(), 3);
  EXPECT_EQ(info.start_time, written.start_time);
  EXPECT_EQ(info.frame_pattern, written.frame_pattern);
  EXPECT_EQ(info.encoding, Encoding::kGamma);
  EXPECT_DOUBLE_EQ(info.gamma, 2.4);
  EXPECT_EQ(info.bit_depth, 16);
  EXPECT_EQ(fs::path(info.scene), (dir_ / ".." / "scene.yaml").lexically_normal());
  EXPECT_EQ(info.ground_truth.per_frame, written.ground_truth.per_frame);
  EXPECT_EQ(info.ground_truth.diff_pattern, written.ground_truth.diff_pattern);
  EXPECT_THAT(info.generator_yaml, HasSubstr("tool: test"));
  EXPECT_THAT(info.generator_yaml, HasSubstr("kind: static"));
  Frame frame;
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(reader.Next(&frame));
    EXPECT_EQ(frame.index, i);
    EXPECT_DOUBLE_EQ(frame.timestamp, i / 25.0);
    EXPECT_EQ(frame.image.depth(), CV_16U);
    EXPECT_EQ(frame.image.at<cv::Vec3w>(0, 0)[0], 1000 * (i + 1));
    EXPECT_THAT(frame.source, HasSubstr(FormatFramePattern("frame_%05d.png", i)));
  }
  EXPECT_FALSE(reader.Next(&frame));
  // The override wins.
  EXPECT_DOUBLE_EQ(RecordingReader::Open((dir_ / "recording.yaml").string(), 10).fps(), 10);
}

TEST_F(Recording, UnknownKeyNamesFileLineAndKey) {
  std::ofstream(dir_ / "recording.yaml") << "fps: 30\nframes: {pattern: \"f_%03d.png\", count: 2}\n"
                                            "encoding: srgb\nbit_dept: 16\n";
  try {
    RecordingReader::Open(dir_.string());
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.line(), 4);
    EXPECT_EQ(e.key(), "bit_dept");
    EXPECT_THAT(e.what(), HasSubstr("recording.yaml:4: bit_dept: unknown key"));
  }
  std::ofstream(dir_ / "recording.yaml") << "fps: 30\nframes: {pattern: \"f_%03d.png\", count: 2, step: 1}\n";
  try {
    LoadRecordingYaml((dir_ / "recording.yaml").string());
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "frames.step");
    EXPECT_EQ(e.line(), 2);
  }
  std::ofstream(dir_ / "recording.yaml") << "fps: 30\nstart_time: yesterday\nvideo: a.mp4\n";
  EXPECT_THROW(LoadRecordingYaml((dir_ / "recording.yaml").string()), ConfigError);
  std::ofstream(dir_ / "recording.yaml") << "fps: 30\n";  // neither frames nor video
  EXPECT_THROW(LoadRecordingYaml((dir_ / "recording.yaml").string()), ConfigError);
}

TEST_F(Recording, MissingFrameIsNamed) {
  RecordingInfo info = Sample();
  WriteRecordingYaml((dir_ / "recording.yaml").string(), info);
  WritePng(dir_ / "frame_00000.png", 8, 6, 1);
  WritePng(dir_ / "frame_00002.png", 8, 6, 1);
  try {
    RecordingReader::Open(dir_.string());
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("frame_00001.png"));
    EXPECT_THAT(e.what(), HasSubstr("missing"));
  }
}

// `count: 2000000000` grew to 5.6 GB in 30 s (an eager list of frame
// names): the count is bounded, and a large valid count costs nothing until
// the first missing frame.
TEST_F(Recording, FrameCountIsBoundedAndFramesAreListedLazily) {
  std::ofstream(dir_ / "recording.yaml") << "fps: 30\nframes: {pattern: \"f_%09d.png\", count: 2000000000}\n";
  try {
    LoadRecordingYaml((dir_ / "recording.yaml").string());
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "frames.count");
    EXPECT_EQ(e.line(), 2);
  }
  std::ofstream(dir_ / "recording.yaml") << "fps: 30\nframes: {pattern: \"f_%09d.png\", count: 10000000}\n";
  WritePng(dir_ / "f_000000000.png", 8, 6, 1);
  const RecordingInfo info = LoadRecordingYaml((dir_ / "recording.yaml").string());
  EXPECT_EQ(info.frame_count, 10000000);
  EXPECT_TRUE(info.frame_files.empty());  // nothing listed up front
  EXPECT_EQ(fs::path(info.FramePath(12)), dir_ / "f_000000012.png");
  try {
    RecordingReader::Open(dir_.string());
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("frame 1 of 10000000 is missing"));
  }
}

TEST_F(Recording, FrameRateAndStartTimeAreValidated) {
  const std::string frames = "frames: {pattern: \"f_%03d.png\", count: 2}\n";
  for (const char* fps : {"1e-300", "1e308", "0.0009", "20000"}) {
    std::ofstream(dir_ / "recording.yaml") << "fps: " << fps << "\n" << frames;
    try {
      LoadRecordingYaml((dir_ / "recording.yaml").string());
      ADD_FAILURE() << "fps " << fps << " accepted";
    } catch (const ConfigError& e) {
      EXPECT_EQ(e.key(), "fps") << e.what();
    }
  }
  for (const char* time : {"2026-13-45T99:99:99Z", "2026-02-29", "2026-04-31T00:00:00Z", "2026-01-01T24:00:00Z",
                           "2026-01-01T12:60:00Z", "2026-01-01T12:00:61Z", "2026-01-01T12:00:00+15:00",
                           "2026-00-10"}) {
    std::ofstream(dir_ / "recording.yaml") << "fps: 30\nstart_time: \"" << time << "\"\n" << frames;
    try {
      LoadRecordingYaml((dir_ / "recording.yaml").string());
      ADD_FAILURE() << "start_time " << time << " accepted";
    } catch (const ConfigError& e) {
      EXPECT_EQ(e.key(), "start_time") << e.what();
    }
  }
  for (const char* time : {"2024-02-29T23:59:60Z", "2000-02-29", "2026-12-31T23:59:59.5+14:00"}) {
    std::ofstream(dir_ / "recording.yaml") << "fps: 0.001\nstart_time: \"" << time << "\"\n" << frames;
    EXPECT_NO_THROW(LoadRecordingYaml((dir_ / "recording.yaml").string())) << time;
  }
  EXPECT_THROW(RecordingReader::Open(dir_.string(), 1e308), std::invalid_argument);
}

TEST_F(Recording, NonRegularRecordingYamlIsRefusedBeforeReading) {
  fs::create_symlink("/dev/zero", dir_ / "recording.yaml");
  try {
    RecordingReader::Open(dir_.string());
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), HasSubstr("not a regular file"));
  }
}

TEST_F(Recording, PlainDirectorySortsNumericallyAndNeedsFps) {
  WritePng(dir_ / "img10.png", 8, 6, 10);
  WritePng(dir_ / "img9.png", 8, 6, 9);
  WritePng(dir_ / "img100.png", 8, 6, 100);
  std::ofstream(dir_ / "notes.txt") << "ignored";
  try {
    RecordingReader::Open(dir_.string());
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("--fps"));
  }
  RecordingReader reader = RecordingReader::Open(dir_.string(), 12.5);
  EXPECT_EQ(reader.info().source, RecordingInfo::Source::kImageDirectory);
  EXPECT_EQ(reader.frame_count(), 3);
  EXPECT_DOUBLE_EQ(reader.fps(), 12.5);
  Frame frame;
  std::vector<int> values;
  while (reader.Next(&frame)) values.push_back(frame.image.at<cv::Vec3w>(0, 0)[0]);
  EXPECT_EQ(values, (std::vector<int>{9, 10, 100}));
  EXPECT_DOUBLE_EQ(frame.timestamp, 2 / 12.5);
}

TEST_F(Recording, MixedSizesNameTheFileAndBothSizes) {
  WritePng(dir_ / "f1.png", 8, 6, 1);
  WritePng(dir_ / "f2.png", 10, 6, 1);
  RecordingReader reader = RecordingReader::Open(dir_.string(), 30);
  Frame frame;
  ASSERT_TRUE(reader.Next(&frame));
  try {
    reader.Next(&frame);
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("f2.png"));
    EXPECT_THAT(e.what(), HasSubstr("10x6"));
    EXPECT_THAT(e.what(), HasSubstr("8x6"));
  }
}

TEST_F(Recording, CorruptFramesAreNamed) {
  WritePng(dir_ / "f1.png", 8, 6, 1);
  std::ofstream(dir_ / "f2.png") << "\x89PNG\r\n\x1a\n this is not a png";
  std::ofstream(dir_ / "f3.exr") << "not an exr";
  RecordingReader reader = RecordingReader::Open(dir_.string(), 30);
  Frame frame;
  ASSERT_TRUE(reader.Next(&frame));
  try {
    reader.Next(&frame);
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("f2.png"));
  }
  try {
    reader.Next(&frame);
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("f3.exr"));
  }
}

// Decoding ahead on several threads changes nothing a reader sees: the
// same frames in the same order, each bad one reported once at its place.
TEST_F(Recording, ReadAheadKeepsOrderAndErrors) {
  for (int i = 1; i <= 9; ++i) {
    if (i == 4 || i == 7) {
      std::ofstream(dir_ / fmt::format("f{}.png", i)) << "\x89PNG\r\n\x1a\n this is not a png";
    } else {
      WritePng(dir_ / fmt::format("f{}.png", i), 8, 6, 100 * i);
    }
  }
  auto read_all = [&](int ahead) {
    RecordingReader reader = RecordingReader::Open(dir_.string(), 30);
    reader.set_read_ahead(ahead);
    std::vector<std::string> seen;
    while (true) {
      Frame frame;
      try {
        if (!reader.Next(&frame)) break;
        seen.push_back(fmt::format("{} {} {}", frame.index, fs::path(frame.source).filename().string(),
                                   frame.image.at<cv::Vec3w>(0, 0)[0]));
      } catch (const std::runtime_error& e) {
        seen.push_back(std::string("error ") + (std::string(e.what()).find("f4.png") != std::string::npos ? "f4"
                                                : std::string(e.what()).find("f7.png") != std::string::npos ? "f7"
                                                                                                            : "?"));
      }
    }
    return seen;
  };
  const std::vector<std::string> one = read_all(1);
  ASSERT_EQ(one.size(), 9u);
  EXPECT_EQ(one[3], "error f4");
  EXPECT_EQ(one[8], "8 f9.png 900");
  EXPECT_EQ(read_all(4), one);
  EXPECT_EQ(read_all(16), one);
}

TEST_F(Recording, VideoFile) {
  const fs::path video = dir_ / "clip.avi";
  {
    cv::VideoWriter writer;
    if (!writer.open(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 15, cv::Size(32, 24), true))
      GTEST_SKIP() << "this OpenCV build cannot write MJPG .avi files";
    for (int i = 0; i < 5; ++i) writer.write(cv::Mat(24, 32, CV_8UC3, cv::Scalar(40 * i, 100, 200)));
  }
  RecordingReader reader = RecordingReader::Open(video.string());
  EXPECT_EQ(reader.info().source, RecordingInfo::Source::kVideo);
  EXPECT_NEAR(reader.fps(), 15, 1e-6);
  EXPECT_EQ(reader.frame_count(), 5);
  Frame frame;
  int n = 0;
  while (reader.Next(&frame)) {
    EXPECT_EQ(frame.image.cols, 32);
    EXPECT_EQ(frame.image.rows, 24);
    EXPECT_EQ(frame.index, n);
    ++n;
  }
  EXPECT_EQ(n, 5);
  // A recording that points at the video.
  std::ofstream(dir_ / "recording.yaml") << "fps: 30\nvideo: clip.avi\nencoding: srgb\nbit_depth: 8\n";
  RecordingReader wrapped = RecordingReader::Open(dir_.string());
  EXPECT_DOUBLE_EQ(wrapped.fps(), 30);
  EXPECT_TRUE(wrapped.Next(&frame));
  // Not a video.
  std::ofstream(dir_ / "junk.mp4") << "nothing here";
  try {
    RecordingReader::Open((dir_ / "junk.mp4").string());
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("junk.mp4"));
  }
}

}  // namespace
}  // namespace umbra
