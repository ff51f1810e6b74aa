// IP cameras as a FrameSource (daemon/source.h): `source: rtsp://...` or
// `http(s)://...` (MJPEG, multipart/x-mixed-replace) read through OpenCV's
// cv::VideoCapture with the FFmpeg backend (this OpenCV also has GStreamer;
// FFmpeg takes the open / read timeouts below). Behaves as the V4L2 source:
// no frame within v4l2.timeout_s, or a failed read, is kLost; Reconnect()
// reopens with the `reconnect:` back-off (initial_s doubling up to max_s);
// a frame that is empty or not the size of the stream's first frame is
// kRetry and counted in bad_frames(). `credentials_file` (one line
// user:password) is put into the URL when the stream is opened; the URL is
// only ever logged or described with its credentials redacted.
//
// Thread-compatible: one thread uses a source.
#pragma once

#include <memory>
#include <string>

#include "daemon/source.h"

namespace umbra {

struct CameraConfig;

// Opens camera.source (CameraConfig::is_ip()). Throws std::runtime_error
// naming the redacted URL when the credentials file cannot be read or the
// stream does not open (the daemon retries under systemd's Restart=, as with
// a V4L2 device absent at start-up).
std::unique_ptr<FrameSource> OpenIpSource(const CameraConfig& camera);

// "rtsp://user:pw@cam/x" -> "rtsp://***@cam/x"; a URL without credentials is returned as it is.
std::string RedactUrl(const std::string& url);
// `url` with "user:password" (percent-encoded as userinfo needs) after the
// scheme, replacing any credentials it had; `user_password` empty = `url` unchanged.
std::string UrlWithCredentials(const std::string& url, const std::string& user_password);

}  // namespace umbra
