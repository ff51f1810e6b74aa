// Recordings: sequences of camera frames on disk, as written by
// `umbra render --sequence` and read by the daemon's offline paths. The
// format is documented in recordings/README.md. Three sources open alike:
//   (a) a recording directory holding `recording.yaml` (or that file itself),
//   (b) a plain directory of numbered images (sorted numerically by the last
//       run of digits in each file name; needs a frame rate),
//   (c) a video file any OpenCV VideoCapture backend decodes.
// recording.yaml is strictly checked like scene files: every problem is a
// ConfigError "FILE:LINE: KEY: what is wrong", unknown keys included.
// Frame-level problems (missing, unreadable, mixed sizes) are
// std::runtime_error naming the file. Thread-compatible.
#pragma once

#include <deque>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "estimator/scene.h"

namespace umbra {

struct GroundTruthPaths {
  // printf patterns with one integer conversion (e.g. "truth/frame_%05d.yaml"),
  // relative to the recording directory; empty = not recorded.
  std::string per_frame;     // per-frame YAML: occluder parameters, global scale
  std::string env_pattern;   // per-frame env map actually used (EXR)
  std::string diff_pattern;  // per-frame true differential map at the model's env resolution (EXR)
};

struct RecordingInfo {
  enum class Source { kRecording, kImageDirectory, kVideo };
  Source source = Source::kRecording;
  std::string path;       // what was opened (as given)
  std::string directory;  // the recording directory (or the video's directory); relative names resolve here
  double fps = 0;         // frames per second, in [limits::kMinFps, limits::kMaxFps] (estimator/limits.h)
  std::string start_time;     // ISO 8601 with valid calendar fields, may be empty (plain directories, videos)
  std::string frame_pattern;  // e.g. "frame_%05d.png" (recordings with frames)
  // Frames (for videos: what the container reports, may be approximate); a
  // recording.yaml `count` is at most limits::kMaxRecordingFrames.
  int frame_count = 0;
  std::string video;          // video file name, relative to directory (recordings with video) or the path
  Encoding encoding = Encoding::kSrgb;  // how the frame values are encoded
  double gamma = 2.2;                   // for Encoding::kGamma
  int bit_depth = 16;                   // 8, 12, 16 (integer) or 32 (float EXR)
  std::string scene;                    // scene file, resolved against directory; empty = not given
  GroundTruthPaths ground_truth;
  std::string generator_yaml;  // the `generator` mapping as YAML text; empty = none
  std::vector<std::string> frame_files;  // resolved frame paths of plain directories (patterns: FramePath)

  // Frame i's file (pattern or plain directory), 0 <= i < frame_count; made
  // on demand so that a large count costs no memory up front.
  std::string FramePath(int i) const;
};

struct Frame {
  cv::Mat image;            // as decoded: 8U / 16U (grey, BGR, BGRA), or 32F (BGR / grey) for EXR
  bool is_linear_float = false;  // true for EXR frames (linear values)
  int index = 0;            // 0-based
  double timestamp = 0;     // seconds from the start: index / fps
  std::string source;       // file name (or "VIDEO#index")
};

// "frame_%05d.png" and 12 -> "frame_00012.png". The pattern must hold exactly
// one conversion %d / %Nd / %0Nd (and "%%" for a literal percent sign);
// throws std::invalid_argument otherwise.
std::string FormatFramePattern(const std::string& pattern, int index);

// Reads and validates a recording.yaml (frame files are not checked here).
// Throws ConfigError.
RecordingInfo LoadRecordingYaml(const std::string& yaml_path);

// Writes recording.yaml for `info` (fps, start_time, frames or video,
// encoding, gamma, bit_depth, scene, ground_truth, generator), atomically.
// info.scene is written as given.
void WriteRecordingYaml(const std::string& yaml_path, const RecordingInfo& info);

class RecordingReader {
 public:
  // Opens a recording directory (or its recording.yaml), a plain directory of
  // numbered images or a video file. fps_override > 0 replaces the recorded
  // frame rate. Throws ConfigError for a bad recording.yaml and
  // std::runtime_error naming the file for a missing frame (the first one), an
  // empty directory, a directory without frame rate ("give it with --fps"),
  // or a video that cannot be opened.
  static RecordingReader Open(const std::string& path, double fps_override = 0);

  RecordingReader(RecordingReader&&) noexcept;
  RecordingReader& operator=(RecordingReader&&) noexcept;
  ~RecordingReader();

  // The next frame; false at the end. Throws std::runtime_error naming the
  // file if it cannot be decoded, or if its size differs from the first
  // frame's (both sizes in the message).
  // A frame that fails is skipped by the following call.
  bool Next(Frame* frame);

  // Image files: decode the next n frames together, on TBB's threads
  // (default 1: one at a time). Frames, errors and their order are as
  // without it; a replay as fast as possible is then not held to one core's
  // decoding rate.
  void set_read_ahead(int n) { read_ahead_ = n < 1 ? 1 : n; }

  int frame_count() const { return info_.frame_count; }
  double fps() const { return info_.fps; }
  const RecordingInfo& info() const { return info_; }

 private:
  RecordingReader();
  struct Video;
  struct Decoded;  // a frame decoded ahead, or why it could not be
  RecordingInfo info_;
  int next_ = 0;
  int read_ahead_ = 1;
  std::deque<Decoded> ahead_;
  cv::Size first_size_;
  std::string first_name_;
  std::unique_ptr<Video> video_;
};

}  // namespace umbra
