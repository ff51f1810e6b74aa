// Where umbrad's frames come from: a V4L2 camera (daemon/v4l2_capture.h) or
// a recording (io/recording.h: recording directories, numbered images,
// videos), behind one interface so that the pipeline (daemon/pipeline.h)
// cannot tell them apart. Sources are used from one thread.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <variant>

#include <opencv2/core.hpp>

namespace umbra {

struct CameraConfig;
struct RecordingInfo;
class V4l2Device;

struct SourceFrame {
  cv::Mat image;                 // 8U / 16U grey or BGR, or 32F linear (EXR)
  bool is_linear_float = false;  // 32F linear values (no saturation test, no encoding)
  long index = 0;                // 0-based, counting every frame the source delivered (loops continue counting)
  double timestamp_s = 0;        // monotonic: the buffer's timestamp (V4L2) or index / fps (recordings)
  double wall_time = 0;          // seconds since the Unix epoch (recordings: start_time + timestamp)
  std::string name;              // file name or "v4l2 seq N", for messages
  std::uint32_t dropped_before = 0;  // frames the source lost just before this one
};

// What the capture side tells the pipeline, in order with the frames
// (daemon/pipeline/capture.h): a frame, or a change of the camera's state.
struct CameraLost {
  double wall_time = 0;  // seconds since the Unix epoch when the source reported the loss
};
struct CameraFound {
  double wall_time = 0;  // when the source was reopened
};
struct SourceEnded {};  // the recording ended or the run was stopped: nothing follows
using SourceMessage = std::variant<SourceFrame, CameraLost, CameraFound, SourceEnded>;

enum class SourceStatus {
  kFrame,    // *frame holds a new frame
  kRetry,    // nothing this time (a bad buffer, an undecodable file); call again
  kLost,     // the camera is gone; call Reconnect
  kEnd,      // end of a recording
  kStopped,  // the stop flag was raised
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual SourceStatus Next(SourceFrame* frame, const std::atomic<bool>& stop) = 0;
  // After kLost: reopens with back-off; false if stopped first.
  virtual bool Reconnect(const std::atomic<bool>& stop) { return false; }
  virtual std::string Describe() const = 0;
  // A live camera (frames are skipped when the solve falls behind) rather
  // than a recording replayed as fast as possible (nothing is skipped).
  virtual bool live() const = 0;
  virtual double fps() const = 0;  // nominal frame rate (0 = unknown)
  virtual long reconnects() const { return 0; }
  virtual long dropped() const { return 0; }  // frames lost by the source (sequence gaps)
  virtual long bad_frames() const { return 0; }  // frames the source could not decode
  // The recording's description when the source is a recording directory
  // (its ground truth lives there), else nullptr.
  virtual const RecordingInfo* recording() const { return nullptr; }
};

// Opens camera.source: "v4l2:PATH" for a V4L2 device, an rtsp:// or
// http(s):// URL for an IP camera (daemon/ip_source.h), anything else a
// recording path (io/recording.h). Throws std::runtime_error (or
// ConfigError for a bad recording.yaml) naming the source if it cannot be
// opened; a V4L2 device that is absent at start-up is an error too (the
// daemon retries under systemd's Restart=).
std::unique_ptr<FrameSource> OpenSource(const CameraConfig& camera);

// The V4L2 source on a given device implementation (tests pass an emulated
// device; OpenSource uses the real system calls). camera.source must be v4l2:PATH.
std::unique_ptr<FrameSource> OpenV4l2Source(const CameraConfig& camera, std::unique_ptr<V4l2Device> device);

// "2026-06-01T12:00:00Z", "2026-06-01T12:00:00.25+02:00", "2026-06-01" ->
// seconds since the Unix epoch; false if it is not ISO 8601.
bool ParseIsoTime(const std::string& text, double* unix_seconds);

}  // namespace umbra
