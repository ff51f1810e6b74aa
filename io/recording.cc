#include "io/recording.h"

#include <algorithm>
#include <cctype>
#include <climits>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <stdexcept>

#include <tbb/parallel_for.h>
#include <opencv2/videoio.hpp>
#include <spdlog/fmt/fmt.h>
#include <yaml-cpp/yaml.h>

#include "estimator/limits.h"
#include "io/atomic_file.h"
#include "io/exr_io.h"
#include "io/cv_plugin.h"
#include "io/image_codec.h"
#include "io/image_header.h"
#include "io/image_io.h"
#include "io/scene_file.h"
#include "io/strict_yaml.h"

namespace umbra {

namespace fs = std::filesystem;

std::string FormatFramePattern(const std::string& pattern, int index) {
  std::string out;
  int conversions = 0;
  for (std::size_t i = 0; i < pattern.size(); ++i) {
    if (pattern[i] != '%') {
      out += pattern[i];
      continue;
    }
    if (i + 1 < pattern.size() && pattern[i + 1] == '%') {
      out += '%';
      ++i;
      continue;
    }
    std::size_t j = i + 1;
    const bool zero = j < pattern.size() && pattern[j] == '0';
    if (zero) ++j;
    int width = 0;
    while (j < pattern.size() && std::isdigit(static_cast<unsigned char>(pattern[j])) && width < 100)
      width = width * 10 + (pattern[j++] - '0');
    if (j >= pattern.size() || pattern[j] != 'd' || width > 20)
      throw std::invalid_argument("frame pattern '" + pattern + "': only %d, %Nd or %0Nd conversions are allowed");
    std::string digits = std::to_string(index);
    while (static_cast<int>(digits.size()) < width) digits.insert(digits.begin(), zero ? '0' : ' ');
    out += digits;
    ++conversions;
    i = j;
  }
  if (conversions != 1)
    throw std::invalid_argument("frame pattern '" + pattern + "' must hold exactly one %d conversion");
  return out;
}

namespace {

void CheckPattern(const YamlValue& value, const std::string& pattern) {
  try {
    FormatFramePattern(pattern, 0);
  } catch (const std::invalid_argument& e) {
    value.Fail(e.what());
  }
}

// The shape and the calendar: month 1-12, a day that month has (leap years
// included), hour 0-23, minute 0-59, second 0-60 (a leap second), offset
// hours 0-14 and minutes 0-59.
bool IsIso8601(const std::string& s) {
  static const std::regex re(
      R"(^(\d{4})-(\d{2})-(\d{2})([T ](\d{2}):(\d{2})(:(\d{2})(\.\d+)?)?(Z|[+-](\d{2})(:?(\d{2}))?)?)?$)");
  std::smatch m;
  if (!std::regex_match(s, m, re)) return false;
  auto field = [&](int i) { return m[i].matched ? std::stoi(m[i].str()) : 0; };
  const int year = field(1), month = field(2), day = field(3);
  if (month < 1 || month > 12 || day < 1) return false;
  static const int kDays[] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
  const bool leap = (year % 4 == 0 && year % 100 != 0) || year % 400 == 0;
  if (day > kDays[month - 1] + (month == 2 && leap ? 1 : 0)) return false;
  return field(5) <= 23 && field(6) <= 59 && field(8) <= 60 && field(11) <= 14 && field(13) <= 59;
}

const char* EncodingName(Encoding e) {
  switch (e) {
    case Encoding::kSrgb: return "srgb";
    case Encoding::kGamma: return "gamma";
    case Encoding::kLinear: return "linear";
  }
  return "srgb";
}

bool IsImageFile(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  static const std::set<std::string> kExtensions = {".png", ".jpg", ".jpeg", ".tif", ".tiff",
                                                    ".exr", ".bmp", ".pgm", ".ppm"};
  return kExtensions.count(ext) > 0;
}

bool IsExr(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext == ".exr";
}

std::string SizeText(const cv::Size& s) { return fmt::format("{}x{}", s.width, s.height); }

}  // namespace

RecordingInfo LoadRecordingYaml(const std::string& yaml_path) {
  const YamlDocument doc = LoadYamlDocument(yaml_path);
  if (doc.empty()) throw ConfigError(yaml_path, 0, "", "the file is empty");
  const YamlMap top(doc.Root(), {"fps", "start_time", "frames", "video", "encoding", "gamma", "bit_depth", "scene",
                                 "ground_truth", "generator"});
  RecordingInfo info;
  info.source = RecordingInfo::Source::kRecording;
  info.path = yaml_path;
  info.directory = fs::path(yaml_path).parent_path().string();
  if (info.directory.empty()) info.directory = ".";
  const fs::path dir(info.directory);

  const YamlValue fps = top.Require("fps");
  info.fps = fps.Number();
  // Beyond these, timestamps (index / fps) overflow or round to 0.
  if (!(info.fps >= limits::kMinFps && info.fps <= limits::kMaxFps))
    fps.Fail(fmt::format("must be in [{:g}, {:g}] frames per second, not {:g}", limits::kMinFps, limits::kMaxFps,
                         info.fps));
  if (const auto e = top.Get("start_time")) {
    info.start_time = e->String();
    if (!IsIso8601(info.start_time))
      e->Fail("must be an ISO 8601 date-time such as 2026-01-31T14:05:00Z, not '" + info.start_time + "'");
  }
  if (top.Has("frames") == top.Has("video"))
    throw ConfigError(yaml_path, top.self().line, top.Has("frames") ? "video" : "frames",
                      "give exactly one of `frames: {pattern, count}` and `video: FILE`");
  if (const auto e = top.Get("frames")) {
    const YamlMap frames(*e, {"pattern", "count"});
    const YamlValue pattern = frames.Require("pattern");
    info.frame_pattern = pattern.String();
    CheckPattern(pattern, info.frame_pattern);
    info.frame_count = static_cast<int>(frames.Require("count").Integer(1, limits::kMaxRecordingFrames));
  } else {
    info.video = top.Require("video").String();
  }
  if (const auto e = top.Get("encoding")) {
    const std::string encoding = e->Enum({"srgb", "linear", "gamma"});
    info.encoding = encoding == "srgb" ? Encoding::kSrgb : encoding == "linear" ? Encoding::kLinear : Encoding::kGamma;
  }
  if (const auto e = top.Get("gamma")) {
    info.gamma = e->Number();
    if (!(info.gamma > 0)) e->Fail("must be > 0");
  }
  if (const auto e = top.Get("bit_depth")) {
    info.bit_depth = e->Int();
    if (info.bit_depth != 8 && info.bit_depth != 12 && info.bit_depth != 16 && info.bit_depth != 32)
      e->Fail("must be 8, 12, 16 or 32 (float)");
  }
  if (const auto e = top.Get("scene")) info.scene = (dir / e->String()).lexically_normal().string();
  if (const auto e = top.Get("ground_truth")) {
    const YamlMap gt(*e, {"per_frame", "env_pattern", "diff_pattern"});
    auto pattern = [&](const std::string& name, std::string* out) {
      const auto p = gt.Get(name);
      if (!p) return;
      *out = p->String();
      CheckPattern(*p, *out);
    };
    pattern("per_frame", &info.ground_truth.per_frame);
    pattern("env_pattern", &info.ground_truth.env_pattern);
    pattern("diff_pattern", &info.ground_truth.diff_pattern);
  }
  if (const auto e = top.Get("generator")) {
    if (!e->node.IsMap()) e->Fail("must be a mapping of the generator's settings");
    YAML::Emitter out;
    out << e->node;
    info.generator_yaml = out.c_str();
  }
  return info;
}

std::string RecordingInfo::FramePath(int i) const {
  if (!frame_files.empty()) return frame_files.at(static_cast<std::size_t>(i));
  return (fs::path(directory) / FormatFramePattern(frame_pattern, i)).string();
}

void WriteRecordingYaml(const std::string& yaml_path, const RecordingInfo& info) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  out << YAML::Key << "fps" << YAML::Value << info.fps;
  if (!info.start_time.empty()) out << YAML::Key << "start_time" << YAML::Value << YAML::DoubleQuoted
                                    << info.start_time;
  if (!info.video.empty()) {
    out << YAML::Key << "video" << YAML::Value << info.video;
  } else {
    out << YAML::Key << "frames" << YAML::Value << YAML::BeginMap << YAML::Key << "pattern" << YAML::Value
        << YAML::DoubleQuoted << info.frame_pattern << YAML::Key << "count" << YAML::Value << info.frame_count
        << YAML::EndMap;
  }
  out << YAML::Key << "encoding" << YAML::Value << EncodingName(info.encoding);
  if (info.encoding == Encoding::kGamma) out << YAML::Key << "gamma" << YAML::Value << info.gamma;
  out << YAML::Key << "bit_depth" << YAML::Value << info.bit_depth;
  if (!info.scene.empty()) out << YAML::Key << "scene" << YAML::Value << info.scene;
  const GroundTruthPaths& gt = info.ground_truth;
  if (!gt.per_frame.empty() || !gt.env_pattern.empty() || !gt.diff_pattern.empty()) {
    out << YAML::Key << "ground_truth" << YAML::Value << YAML::BeginMap;
    if (!gt.per_frame.empty()) out << YAML::Key << "per_frame" << YAML::Value << YAML::DoubleQuoted << gt.per_frame;
    if (!gt.env_pattern.empty())
      out << YAML::Key << "env_pattern" << YAML::Value << YAML::DoubleQuoted << gt.env_pattern;
    if (!gt.diff_pattern.empty())
      out << YAML::Key << "diff_pattern" << YAML::Value << YAML::DoubleQuoted << gt.diff_pattern;
    out << YAML::EndMap;
  }
  if (!info.generator_yaml.empty()) out << YAML::Key << "generator" << YAML::Value << YAML::Load(info.generator_yaml);
  out << YAML::EndMap;
  const std::string text = std::string("# A umbra recording (format: recordings/README.md).\n") + out.c_str() + "\n";
  WriteFileAtomically(yaml_path, text.data(), text.size());
}

struct RecordingReader::Video {
  std::unique_ptr<VideoStream> capture;  // OpenCV's videoio, loaded for the first video (io/cv_plugin.h)

  // A file through OpenCV's file backends only, in this order. cv::CAP_ANY
  // would go on to the camera backends with the file name when FFmpeg and
  // GStreamer cannot read it: gPhoto2 then autodetects cameras, scanning
  // the USB bus once per camera model it knows (about 2500 scans, and as
  // many libusb device lists leaked inside libgphoto2; recording_test under
  // LeakSanitizer found it).
  bool Open(const std::string& path) {
    capture = NewVideoStream("'" + path + "'");
    for (const int api : {cv::CAP_FFMPEG, cv::CAP_GSTREAMER, cv::CAP_OPENCV_MJPEG})
      if (capture->Open(path, api, {})) return true;
    return false;
  }
};

RecordingReader::RecordingReader() = default;
RecordingReader::RecordingReader(RecordingReader&&) noexcept = default;
RecordingReader& RecordingReader::operator=(RecordingReader&&) noexcept = default;
RecordingReader::~RecordingReader() = default;

RecordingReader RecordingReader::Open(const std::string& path, double fps_override) {
  if (fps_override != 0 && !(fps_override >= limits::kMinFps && fps_override <= limits::kMaxFps))
    throw std::invalid_argument(fmt::format("frame rate override {} must be in [{:g}, {:g}]", fps_override,
                                            limits::kMinFps, limits::kMaxFps));
  RecordingReader reader;
  RecordingInfo& info = reader.info_;
  std::error_code ec;
  if (!fs::exists(path, ec)) throw std::runtime_error("'" + path + "': no such file or directory");
  fs::path yaml;
  if (fs::is_directory(path, ec) && fs::exists(fs::path(path) / "recording.yaml", ec))
    yaml = fs::path(path) / "recording.yaml";
  else if (fs::path(path).filename() == "recording.yaml")
    yaml = path;

  std::string video_path;
  if (!yaml.empty()) {
    info = LoadRecordingYaml(yaml.string());
    if (!info.video.empty()) video_path = (fs::path(info.directory) / info.video).string();
    // Stops at the first missing frame: a huge `count` with few files fails fast.
    for (int i = 0; !info.frame_pattern.empty() && i < info.frame_count; ++i)
      if (const std::string file = info.FramePath(i); !fs::is_regular_file(file, ec))
        throw std::runtime_error(
            fmt::format("{}: frame {} of {} is missing: '{}'", yaml.string(), i, info.frame_count, file));
  } else if (fs::is_directory(path, ec)) {
    info.source = RecordingInfo::Source::kImageDirectory;
    info.path = path;
    info.directory = path;
    std::map<long long, std::string> numbered;
    for (const auto& entry : fs::directory_iterator(path)) {
      if (!entry.is_regular_file() || !IsImageFile(entry.path())) continue;
      const std::string stem = entry.path().stem().string();
      std::size_t end = stem.find_last_of("0123456789");
      if (end == std::string::npos) continue;
      std::size_t begin = end;
      while (begin > 0 && std::isdigit(static_cast<unsigned char>(stem[begin - 1]))) --begin;
      const std::string digits = stem.substr(begin, std::min<std::size_t>(end - begin + 1, 17));
      const long long number = std::stoll(digits);
      const auto [it, inserted] = numbered.emplace(number, entry.path().string());
      if (!inserted)
        throw std::runtime_error(fmt::format("'{}': frames '{}' and '{}' have the same number {}", path,
                                             it->second, entry.path().string(), number));
    }
    if (numbered.empty())
      throw std::runtime_error("'" + path + "' holds neither recording.yaml nor numbered image files");
    for (const auto& [number, file] : numbered) info.frame_files.push_back(file);
    info.frame_count = static_cast<int>(info.frame_files.size());
    if (!(fps_override > 0))
      throw std::runtime_error("'" + path + "' is a plain directory of " + std::to_string(info.frame_count) +
                               " images without recording.yaml: give its frame rate with --fps");
    info.fps = fps_override;
    info.encoding = Encoding::kSrgb;
    info.bit_depth = 0;  // per file
  } else {
    info.source = RecordingInfo::Source::kVideo;
    info.path = path;
    info.directory = fs::path(path).parent_path().string();
    info.video = fs::path(path).filename().string();
    info.bit_depth = 8;
    video_path = path;
  }

  if (!video_path.empty()) {
    reader.video_ = std::make_unique<Video>();
    if (!reader.video_->Open(video_path))
      throw std::runtime_error("'" + video_path + "': cannot open the video (no OpenCV backend decodes it, or "
                               "the file is corrupt)");
    const double count = reader.video_->capture->Get(cv::CAP_PROP_FRAME_COUNT);
    info.frame_count = count > 0 ? static_cast<int>(std::lround(count)) : 0;
    if (info.source == RecordingInfo::Source::kVideo) {
      const double fps = reader.video_->capture->Get(cv::CAP_PROP_FPS);
      info.fps = fps >= limits::kMinFps && fps <= limits::kMaxFps ? fps : 0;
    }
  }
  if (fps_override > 0) info.fps = fps_override;
  if (!(info.fps > 0))
    throw std::runtime_error("'" + path + "' does not state its frame rate: give it with --fps");
  return reader;
}

namespace {

// One frame file (PNG, PGM, ... or EXR); throws naming the file.
cv::Mat DecodeFrameFile(const std::string& name, bool* linear) {
  cv::Mat image;
  *linear = false;
  if (IsExr(name)) {
    const EnvImage exr = ReadExr(name);  // throws naming the file
    if (exr.channels == 1) {
      image = cv::Mat(exr.height, exr.width, CV_32FC1);
      std::copy(exr.data.begin(), exr.data.end(), image.ptr<float>(0));
    } else {
      image = cv::Mat(exr.height, exr.width, CV_32FC3);
      for (int r = 0; r < exr.height; ++r) {
        float* row = image.ptr<float>(r);
        for (int c = 0; c < exr.width; ++c)
          for (int ch = 0; ch < 3; ++ch) row[c * 3 + 2 - ch] = exr.at(r, c, ch);  // RGB -> BGR
      }
    }
    *linear = true;
    return image;
  }
  if (!fs::is_regular_file(name)) throw std::runtime_error("'" + name + "': frame file is missing");
  return DecodeImageFile(name, ImageColour::kUnchanged, "frame");  // checks the header's size first
}

}  // namespace

struct RecordingReader::Decoded {
  std::string name, error;
  cv::Mat image;
  bool linear = false;
};

bool RecordingReader::Next(Frame* frame) {
  cv::Mat image;
  std::string name;
  bool linear = false;
  if (video_) {
    if (!video_->capture->Read(&image) || image.empty()) return false;
    name = fmt::format("{}#{}", info_.video, next_);
    ++next_;
  } else {
    if (ahead_.empty()) {
      if (next_ >= info_.frame_count) return false;
      const int count = std::min(read_ahead_, info_.frame_count - next_);
      std::vector<Decoded> batch(static_cast<size_t>(count));
      for (int k = 0; k < count; ++k) batch[static_cast<size_t>(k)].name = info_.FramePath(next_ + k);
      auto decode = [&](size_t k) {
        try {
          batch[k].image = DecodeFrameFile(batch[k].name, &batch[k].linear);
        } catch (const std::exception& e) {
          batch[k].error = e.what();
        }
      };
      if (count == 1) {
        decode(0);
      } else {
        tbb::parallel_for(size_t{0}, batch.size(), decode);
      }
      for (Decoded& d : batch) ahead_.push_back(std::move(d));
    }
    Decoded d = std::move(ahead_.front());
    ahead_.pop_front();
    ++next_;  // a bad frame is reported once; the next call moves on
    if (!d.error.empty()) throw std::runtime_error(d.error);
    image = std::move(d.image);
    name = std::move(d.name);
    linear = d.linear;
  }
  const int index = next_ - 1;
  const cv::Size size = image.size();
  if (first_name_.empty()) {
    first_size_ = size;
    first_name_ = name;
  } else if (size != first_size_) {
    throw std::runtime_error(fmt::format("'{}': frame is {} but the first frame '{}' is {} (mixed sizes)", name,
                                         SizeText(size), first_name_, SizeText(first_size_)));
  }
  frame->image = image;
  frame->is_linear_float = linear;
  frame->index = index;
  frame->timestamp = index / info_.fps;
  frame->source = name;
  return true;
}

}  // namespace umbra
