// V4L2 memory-mapped capture; see v4l2_capture.h. The kernel rules followed
// here are those of docs.kernel.org/userspace-api/media/v4l/ (mmap streaming,
// VIDIOC_* pages); where drivers are known to bend them a comment says so.
#include "daemon/v4l2_capture.h"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <sys/mman.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <thread>
#include <utility>

#include <spdlog/fmt/fmt.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <opencv2/imgproc.hpp>

#include "io/image_codec.h"

namespace umbra {
namespace {

// Longest single poll, so that `stop` is seen within this many milliseconds.
constexpr int kPollSliceMs = 100;
// Longest single sleep of the reconnect back-off, for the same reason.
constexpr double kSleepSliceS = 0.05;
// Repeated per-frame warnings (error buffers, drops, decode failures) at most this often.
constexpr double kWarnIntervalS = 5.0;
// Failed reconnect attempts (the back-off alone would still warn every reconnect_max_s).
constexpr double kReconnectWarnIntervalS = 60.0;
// Bounds for enumerations, against drivers that never return EINVAL.
constexpr int kMaxFormats = 256;
constexpr int kMaxControls = 4096;

// The pixel formats we decode, in the order "auto" prefers them: raw
// single-channel first (linear-friendly, no chroma subsampling), MJPG last (lossy).
constexpr std::uint32_t kDecodable[] = {V4L2_PIX_FMT_GREY, V4L2_PIX_FMT_Y16, V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_MJPEG};

bool Decodable(std::uint32_t pixelformat) {
  return std::find(std::begin(kDecodable), std::end(kDecodable), pixelformat) != std::end(kDecodable);
}

std::uint32_t FormatFromName(const std::string& name) {
  if (name == "GREY") return V4L2_PIX_FMT_GREY;
  if (name == "Y16") return V4L2_PIX_FMT_Y16;
  if (name == "YUYV") return V4L2_PIX_FMT_YUYV;
  if (name == "MJPG") return V4L2_PIX_FMT_MJPEG;
  return 0;
}

// Bytes per pixel of the uncompressed formats (0 for MJPG).
int BytesPerPixel(std::uint32_t pixelformat) {
  switch (pixelformat) {
    case V4L2_PIX_FMT_GREY: return 1;
    case V4L2_PIX_FMT_Y16:
    case V4L2_PIX_FMT_YUYV: return 2;
    default: return 0;
  }
}

struct NamedControl {
  const char* name;
  std::uint32_t id;
};
// Common camera controls. The first name of each id is the one we report; the
// others are the spellings of newer kernels (v4l2-ctl prints the driver's name
// lower-cased with '_' for other characters, and kernel 5.x renamed several).
constexpr NamedControl kControlNames[] = {
    {"brightness", V4L2_CID_BRIGHTNESS},
    {"contrast", V4L2_CID_CONTRAST},
    {"saturation", V4L2_CID_SATURATION},
    {"hue", V4L2_CID_HUE},
    {"gamma", V4L2_CID_GAMMA},
    {"sharpness", V4L2_CID_SHARPNESS},
    {"backlight_compensation", V4L2_CID_BACKLIGHT_COMPENSATION},
    {"gain", V4L2_CID_GAIN},
    {"analogue_gain", V4L2_CID_ANALOGUE_GAIN},
    {"autogain", V4L2_CID_AUTOGAIN},
    {"gain_automatic", V4L2_CID_AUTOGAIN},
    {"auto_white_balance", V4L2_CID_AUTO_WHITE_BALANCE},
    {"white_balance_automatic", V4L2_CID_AUTO_WHITE_BALANCE},
    {"white_balance_temperature_auto", V4L2_CID_AUTO_WHITE_BALANCE},
    {"white_balance_temperature", V4L2_CID_WHITE_BALANCE_TEMPERATURE},
    {"red_balance", V4L2_CID_RED_BALANCE},
    {"blue_balance", V4L2_CID_BLUE_BALANCE},
    {"power_line_frequency", V4L2_CID_POWER_LINE_FREQUENCY},
    {"exposure", V4L2_CID_EXPOSURE},
    {"exposure_auto", V4L2_CID_EXPOSURE_AUTO},
    {"auto_exposure", V4L2_CID_EXPOSURE_AUTO},
    {"exposure_absolute", V4L2_CID_EXPOSURE_ABSOLUTE},
    {"exposure_time_absolute", V4L2_CID_EXPOSURE_ABSOLUTE},
    {"exposure_auto_priority", V4L2_CID_EXPOSURE_AUTO_PRIORITY},
    {"exposure_dynamic_framerate", V4L2_CID_EXPOSURE_AUTO_PRIORITY},
    {"focus_absolute", V4L2_CID_FOCUS_ABSOLUTE},
    {"focus_auto", V4L2_CID_FOCUS_AUTO},
    {"focus_automatic_continuous", V4L2_CID_FOCUS_AUTO},
    {"zoom_absolute", V4L2_CID_ZOOM_ABSOLUTE},
    {"pan_absolute", V4L2_CID_PAN_ABSOLUTE},
    {"tilt_absolute", V4L2_CID_TILT_ABSOLUTE},
    {"iso_sensitivity", V4L2_CID_ISO_SENSITIVITY},
    {"horizontal_flip", V4L2_CID_HFLIP},
    {"vertical_flip", V4L2_CID_VFLIP},
};

std::string ControlName(std::uint32_t id) {
  for (const NamedControl& c : kControlNames)
    if (c.id == id) return c.name;
  return fmt::format("0x{:08x}", id);
}

// v4l2-ctl's spelling of a driver's control name: "Exposure Time, Absolute" -> exposure_time_absolute.
std::string CanonicalName(const std::string& name) {
  std::string out;
  for (const char ch : name) {
    const unsigned char c = static_cast<unsigned char>(ch);
    if (std::isalnum(c)) {
      out += static_cast<char>(std::tolower(c));
    } else if (!out.empty() && out.back() != '_') {
      out += '_';
    }
  }
  while (!out.empty() && out.back() == '_') out.pop_back();
  return out;
}

std::string ErrnoText(int negative_errno) { return std::strerror(-negative_errno); }

double NowS() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

std::shared_ptr<spdlog::logger> V4l2Logger() {
  if (auto logger = spdlog::get("v4l2")) return logger;
  try {
    return spdlog::stderr_color_mt("v4l2");
  } catch (const spdlog::spdlog_ex&) {  // another thread registered it first
    return spdlog::get("v4l2");
  }
}

// Sequence numbers missing between two consecutive ones. A sequence that does
// not advance (drivers that leave it 0) or goes backwards counts as no gap.
std::uint32_t SequenceGap(std::uint32_t previous, std::uint32_t current) {
  const std::uint32_t step = current - previous;  // modulo 2^32: wraps correctly
  if (step == 0 || step > (1u << 31)) return 0;
  return step - 1;
}

}  // namespace

std::uint32_t V4l2ControlId(const std::string& name) {
  for (const NamedControl& c : kControlNames)
    if (name == c.name) return c.id;
  return 0;
}

std::string FourccToString(std::uint32_t fourcc) {
  std::string s;
  for (int i = 0; i < 4; ++i) {
    const char c = static_cast<char>((fourcc >> (8 * i)) & 0xff);
    s += std::isprint(static_cast<unsigned char>(c)) ? c : '.';
  }
  while (!s.empty() && s.back() == ' ') s.pop_back();  // "Y16 " -> "Y16"
  return s;
}

std::vector<std::string> V4l2Options::Check() const {
  std::vector<std::string> errors;
  if (device.empty()) errors.push_back("device must be set (e.g. /dev/video0 or /dev/v4l/by-id/...)");
  if (width <= 0 || height <= 0)
    errors.push_back(fmt::format("width and height must be > 0, got {}x{}", width, height));
  if (format != "auto" && FormatFromName(format) == 0)
    errors.push_back("format must be GREY, Y16, YUYV, MJPG or auto, got '" + format + "'");
  if (!(fps >= 0) || !std::isfinite(fps)) errors.push_back(fmt::format("fps must be finite and >= 0, got {}", fps));
  if (buffers < 1 || buffers > 32) errors.push_back(fmt::format("buffers must be in [1, 32], got {}", buffers));
  if (timeout_ms <= 0) errors.push_back(fmt::format("timeout_ms must be > 0, got {}", timeout_ms));
  if (!(reconnect_initial_s > 0) || !std::isfinite(reconnect_initial_s))
    errors.push_back(fmt::format("reconnect_initial_s must be finite and > 0, got {}", reconnect_initial_s));
  if (!(reconnect_max_s >= reconnect_initial_s) || !std::isfinite(reconnect_max_s))
    errors.push_back(fmt::format("reconnect_max_s must be finite and >= reconnect_initial_s ({}), got {}",
                                 reconnect_initial_s, reconnect_max_s));
  for (const V4l2Control& c : controls)
    if (c.id == 0 && c.name.empty()) errors.push_back("a control needs a name or an id");
  return errors;
}

V4l2Capture::V4l2Capture(V4l2Options options, std::unique_ptr<V4l2Device> device)
    : options_(std::move(options)), device_(std::move(device)), log_(V4l2Logger()) {
  if (!device_) throw std::invalid_argument("V4l2Capture for " + options_.device + ": no V4l2Device given");
  if (const auto errors = options_.Check(); !errors.empty()) {
    std::string s;
    for (const std::string& e : errors) s += (s.empty() ? "" : "; ") + e;
    throw std::invalid_argument("v4l2 options for '" + options_.device + "': " + s);
  }
}

V4l2Capture::~V4l2Capture() { Close(); }

int V4l2Capture::Xioctl(unsigned long request, void* arg) {
  int r;
  do {
    r = device_->Ioctl(fd_, request, arg);
  } while (r < 0 && errno == EINTR);
  return r < 0 ? -errno : 0;
}

void V4l2Capture::Fail(const std::string& what, int negative_errno) {
  std::string message = options_.device + ": " + what;
  if (negative_errno < 0) message += ": " + ErrnoText(negative_errno);
  throw std::runtime_error(message);
}

bool V4l2Capture::ShouldLog(RateLimit* limit, std::uint64_t* suppressed, double interval_s) {
  const double now = NowS();
  if (now - limit->last_s < interval_s) {
    ++limit->suppressed;
    return false;
  }
  *suppressed = limit->suppressed;
  limit->suppressed = 0;
  limit->last_s = now;
  return true;
}

void V4l2Capture::Open() {
  Close();
  try {
    OpenOrThrow();
  } catch (...) {
    Close();
    throw;
  }
}

void V4l2Capture::OpenOrThrow() {
  const std::string& dev = options_.device;
  int fd;
  do {
    fd = device_->Open(dev, O_RDWR | O_NONBLOCK);
  } while (fd < 0 && errno == EINTR);
  if (fd < 0) {
    const int error = errno;
    Fail("cannot open", -error);
  }
  fd_ = fd;
  width_ = height_ = 0;
  pixelformat_ = bytesperline_ = sizeimage_ = 0;
  fps_ = 0;
  applied_.clear();
  have_sequence_ = have_delivered_ = false;
  warned_timestamp_ = false;

  v4l2_capability cap{};
  if (const int r = Xioctl(VIDIOC_QUERYCAP, &cap); r < 0) Fail("VIDIOC_QUERYCAP failed (not a V4L2 device?)", r);
  // device_caps describes this node; capabilities the whole physical device.
  const std::uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
  const std::string card(reinterpret_cast<const char*>(cap.card));
  if (!(caps & V4L2_CAP_VIDEO_CAPTURE)) {
    if (caps & V4L2_CAP_VIDEO_CAPTURE_MPLANE)
      Fail("'" + card + "' is a multi-planar capture device, which is not supported");
    // UVC cameras expose a metadata node next to the video node.
    Fail(
        fmt::format("'{}' is not a video capture device (V4L2_CAP_VIDEO_CAPTURE missing, caps 0x{:08x}); "
                    "for a UVC camera try the other /dev/videoN of the same camera",
                    card, caps));
  }
  if (!(caps & V4L2_CAP_STREAMING))
    Fail(fmt::format("'{}' does not support streaming I/O (V4L2_CAP_STREAMING missing, caps 0x{:08x})", card, caps));
  log_->info("{}: '{}' driver {} bus {}", dev, card, reinterpret_cast<const char*>(cap.driver),
             reinterpret_cast<const char*>(cap.bus_info));

  std::vector<std::uint32_t> formats;
  EnumerateFormats(&formats);
  EnumerateControls();
  NegotiateFormat(formats);
  NegotiateFrameRate();
  ApplyControls();
  StartStreaming();
  log_->info("{}", Describe());
}

void V4l2Capture::EnumerateFormats(std::vector<std::uint32_t>* formats) {
  std::string listed;
  for (std::uint32_t index = 0; index < static_cast<std::uint32_t>(kMaxFormats); ++index) {
    v4l2_fmtdesc desc{};
    desc.index = index;
    desc.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    const int r = Xioctl(VIDIOC_ENUM_FMT, &desc);
    if (r == -EINVAL) break;  // end of the list
    if (r < 0) Fail("VIDIOC_ENUM_FMT failed", r);
    formats->push_back(desc.pixelformat);
    listed += (listed.empty() ? "" : ", ") + FourccToString(desc.pixelformat) + " (" +
              reinterpret_cast<const char*>(desc.description) + ")";
  }
  log_->info("{}: formats: {}", options_.device, listed.empty() ? "none listed" : listed);
}

void V4l2Capture::EnumerateControls() {
  controls_.clear();
  // QUERY_EXT_CTRL (kernel 3.17+) reports 64-bit ranges; QUERYCTRL is the fallback.
  bool extended = true;
  std::uint32_t next = V4L2_CTRL_FLAG_NEXT_CTRL;
  for (int n = 0; n < kMaxControls; ++n) {
    v4l2_query_ext_ctrl q{};
    q.id = next;
    const int r = Xioctl(VIDIOC_QUERY_EXT_CTRL, &q);
    if (r == -ENOTTY && n == 0) {
      extended = false;
      break;
    }
    if (r == -EINVAL) break;  // no further control
    if (r < 0) Fail("VIDIOC_QUERY_EXT_CTRL failed", r);
    next = q.id | V4L2_CTRL_FLAG_NEXT_CTRL;
    if (q.type == V4L2_CTRL_TYPE_CTRL_CLASS) continue;
    controls_.push_back(ControlInfo{q.id, q.name, q.type, q.flags, q.minimum, q.maximum,
                                    static_cast<std::int64_t>(q.step), q.default_value});
  }
  if (!extended) {
    next = V4L2_CTRL_FLAG_NEXT_CTRL;
    for (int n = 0; n < kMaxControls; ++n) {
      v4l2_queryctrl q{};
      q.id = next;
      const int r = Xioctl(VIDIOC_QUERYCTRL, &q);
      if (r == -EINVAL) break;
      if (r < 0) Fail("VIDIOC_QUERYCTRL failed", r);
      next = q.id | V4L2_CTRL_FLAG_NEXT_CTRL;
      if (q.type == V4L2_CTRL_TYPE_CTRL_CLASS) continue;
      controls_.push_back(ControlInfo{q.id, reinterpret_cast<const char*>(q.name), q.type, q.flags, q.minimum,
                                      q.maximum, q.step, q.default_value});
    }
  }
  std::string listed;
  for (const ControlInfo& c : controls_) {
    log_->debug("{}: control {} '{}' (0x{:08x}) type {} range [{}, {}] step {} default {} flags 0x{:x}",
                options_.device, CanonicalName(c.name), c.name, c.id, c.type, c.minimum, c.maximum, c.step,
                c.default_value, c.flags);
    listed += (listed.empty() ? "" : ", ") + CanonicalName(c.name);
  }
  log_->info("{}: {} controls: {}", options_.device, controls_.size(), listed.empty() ? "none" : listed);
}

void V4l2Capture::NegotiateFormat(const std::vector<std::uint32_t>& formats) {
  auto offered = [&](std::uint32_t f) { return std::find(formats.begin(), formats.end(), f) != formats.end(); };
  std::string offered_list;
  for (const std::uint32_t f : formats) offered_list += (offered_list.empty() ? "" : ", ") + FourccToString(f);
  if (offered_list.empty()) offered_list = "none";

  std::uint32_t wanted = 0;
  if (options_.format == "auto") {
    for (const std::uint32_t f : kDecodable)
      if (offered(f)) {
        wanted = f;
        break;
      }
    if (wanted == 0) Fail("offers none of the formats we decode (GREY, Y16, YUYV, MJPG); it offers " + offered_list);
  } else {
    wanted = FormatFromName(options_.format);
    if (!offered(wanted)) Fail("does not offer format " + options_.format + "; it offers " + offered_list);
  }

  v4l2_format format{};
  format.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  format.fmt.pix.width = static_cast<std::uint32_t>(options_.width);
  format.fmt.pix.height = static_cast<std::uint32_t>(options_.height);
  format.fmt.pix.pixelformat = wanted;
  format.fmt.pix.field = V4L2_FIELD_NONE;
  if (const int r = Xioctl(VIDIOC_S_FMT, &format); r < 0)
    Fail(fmt::format("VIDIOC_S_FMT {} {}x{} failed", FourccToString(wanted), options_.width, options_.height), r);

  // S_FMT returns what the driver will actually deliver; that is what we use.
  const v4l2_pix_format& pix = format.fmt.pix;
  if (!Decodable(pix.pixelformat))
    Fail(fmt::format("asked for {}, the driver chose {}, which we do not decode (GREY, Y16, YUYV, MJPG)",
                     FourccToString(wanted), FourccToString(pix.pixelformat)));
  if (pix.width == 0 || pix.height == 0 || pix.width > 65536 || pix.height > 65536)
    Fail(fmt::format("the driver set an unusable size {}x{}", pix.width, pix.height));
  if (pix.pixelformat != wanted)
    log_->warn("{}: asked for format {}, the driver chose {}", options_.device, FourccToString(wanted),
               FourccToString(pix.pixelformat));
  if (static_cast<int>(pix.width) != options_.width || static_cast<int>(pix.height) != options_.height)
    log_->warn("{}: asked for {}x{}, the driver set {}x{}", options_.device, options_.width, options_.height, pix.width,
               pix.height);
  if (pix.field != V4L2_FIELD_NONE && pix.field != V4L2_FIELD_ANY)
    log_->warn("{}: the driver delivers field order {} (interlaced); frames are used as delivered", options_.device,
               pix.field);
  width_ = static_cast<int>(pix.width);
  height_ = static_cast<int>(pix.height);
  pixelformat_ = pix.pixelformat;
  sizeimage_ = pix.sizeimage;
  // A few drivers leave bytesperline 0 for packed formats; it is then the tight row size.
  const std::uint32_t tight = static_cast<std::uint32_t>(width_ * BytesPerPixel(pixelformat_));
  bytesperline_ = std::max(pix.bytesperline, tight);
}

void V4l2Capture::NegotiateFrameRate() {
  v4l2_streamparm parm{};
  parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  const int got = Xioctl(VIDIOC_G_PARM, &parm);
  if (got == -ENODEV) Fail("VIDIOC_G_PARM failed", got);
  const bool settable = got == 0 && (parm.parm.capture.capability & V4L2_CAP_TIMEPERFRAME);
  if (options_.fps > 0) {
    if (!settable) {
      log_->warn(
          "{}: the driver cannot set the frame rate (no V4L2_CAP_TIMEPERFRAME); {} fps requested, using "
          "its default",
          options_.device, options_.fps);
    } else {
      // timeperframe is seconds per frame as a fraction; 1/fps exactly for integer rates.
      v4l2_fract& tpf = parm.parm.capture.timeperframe;
      if (std::abs(options_.fps - std::round(options_.fps)) < 1e-9) {
        tpf.numerator = 1;
        tpf.denominator = static_cast<std::uint32_t>(std::round(options_.fps));
      } else {
        tpf.numerator = 1000;
        tpf.denominator = static_cast<std::uint32_t>(std::round(options_.fps * 1000));
      }
      if (const int r = Xioctl(VIDIOC_S_PARM, &parm); r < 0)
        Fail(fmt::format("VIDIOC_S_PARM {} fps failed", options_.fps), r);
    }
  }
  const v4l2_fract& tpf = parm.parm.capture.timeperframe;
  fps_ = (got == 0 && tpf.numerator > 0 && tpf.denominator > 0) ? double(tpf.denominator) / tpf.numerator : 0;
  if (options_.fps > 0 && settable)
    log_->info("{}: asked for {} fps, the driver set {} fps", options_.device, options_.fps, fps_);
}

const V4l2Capture::ControlInfo* V4l2Capture::FindControl(std::uint32_t id) const {
  for (const ControlInfo& c : controls_)
    if (c.id == id) return &c;
  return nullptr;
}

void V4l2Capture::ApplyControls() {
  const std::string& dev = options_.device;
  if (options_.manual_exposure) {
    // Automatic exposure, gain and white balance would change the pixel values
    // under us; they go off first, so that the manual values below then hold
    // (UVC ignores or refuses exposure_absolute while auto exposure is on).
    const std::pair<std::uint32_t, std::int64_t> autos[] = {
        {V4L2_CID_EXPOSURE_AUTO, V4L2_EXPOSURE_MANUAL},
        {V4L2_CID_AUTOGAIN, 0},
        {V4L2_CID_AUTO_WHITE_BALANCE, 0},
    };
    for (const auto& [id, value] : autos) {
      if (!FindControl(id)) {
        log_->info("{}: has no {} control; nothing to switch off", dev, ControlName(id));
        continue;
      }
      SetControl(id, ControlName(id), value);
    }
  }
  for (const V4l2Control& c : options_.controls) {
    std::uint32_t id = c.id != 0 ? c.id : V4l2ControlId(c.name);
    if (id == 0) {  // not a name we know: maybe the driver's own name for it
      const std::string wanted = CanonicalName(c.name);
      for (const ControlInfo& info : controls_)
        if (CanonicalName(info.name) == wanted) id = info.id;
    }
    if (id == 0) {
      std::string names;
      for (const ControlInfo& info : controls_) names += (names.empty() ? "" : ", ") + CanonicalName(info.name);
      log_->warn("{}: unknown control '{}' (neither a V4L2 name we know nor one of the device's: {}); skipped", dev,
                 c.name, names.empty() ? "none" : names);
      continue;
    }
    SetControl(id, c.name.empty() ? ControlName(id) : c.name, c.value);
  }
}

bool V4l2Capture::SetControl(std::uint32_t id, const std::string& name, std::int64_t value) {
  const std::string& dev = options_.device;
  const ControlInfo* info = FindControl(id);
  if (info && (info->flags & V4L2_CTRL_FLAG_READ_ONLY)) {
    log_->warn("{}: control {} (0x{:08x}) is read-only; not set to {}", dev, name, id, value);
    return false;
  }
  if (info && info->type == V4L2_CTRL_TYPE_INTEGER && (value < info->minimum || value > info->maximum))
    log_->warn("{}: {} = {} is outside the device's range [{}, {}]; the driver may clamp or refuse it", dev, name,
               value, info->minimum, info->maximum);
  if (value < std::numeric_limits<std::int32_t>::min() || value > std::numeric_limits<std::int32_t>::max()) {
    log_->warn("{}: {} = {} does not fit VIDIOC_S_CTRL's 32-bit value; skipped", dev, name, value);
    return false;
  }
  v4l2_control control{};
  control.id = id;
  control.value = static_cast<std::int32_t>(value);
  if (const int r = Xioctl(VIDIOC_S_CTRL, &control); r < 0) {
    if (r == -ENODEV || r == -EIO) Fail(fmt::format("VIDIOC_S_CTRL {} failed", name), r);
    if (r == -EINVAL)
      log_->warn("{}: has no control {} (0x{:08x}) or refuses the value {} (EINVAL); skipped", dev, name, id, value);
    else
      log_->warn("{}: setting {} (0x{:08x}) to {} failed: {}; skipped", dev, name, id, value, ErrnoText(r));
    return false;
  }
  // S_CTRL does not report what the driver made of the value; G_CTRL does.
  v4l2_control readback{};
  readback.id = id;
  std::int64_t actual = value;
  if (const int r = Xioctl(VIDIOC_G_CTRL, &readback); r < 0) {
    if (r == -ENODEV || r == -EIO) Fail(fmt::format("VIDIOC_G_CTRL {} failed", name), r);
    log_->warn("{}: {} set to {} but cannot be read back: {}", dev, name, value, ErrnoText(r));
  } else {
    actual = readback.value;
  }
  if (actual != value)
    log_->warn("{}: {} set to {}, the driver reports {}", dev, name, value, actual);
  else
    log_->info("{}: {} = {}", dev, name, actual);
  applied_.push_back(V4l2Control{name, id, actual});
  return true;
}

void V4l2Capture::StartStreaming() {
  v4l2_requestbuffers request{};
  request.count = static_cast<std::uint32_t>(options_.buffers);
  request.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  request.memory = V4L2_MEMORY_MMAP;
  if (const int r = Xioctl(VIDIOC_REQBUFS, &request); r < 0)
    Fail(fmt::format("VIDIOC_REQBUFS ({} mmap buffers) failed", options_.buffers), r);
  if (request.count == 0) Fail("VIDIOC_REQBUFS granted no buffers");
  if (request.count != static_cast<std::uint32_t>(options_.buffers))
    log_->info("{}: asked for {} buffers, the driver granted {}", options_.device, options_.buffers, request.count);

  for (std::uint32_t i = 0; i < request.count; ++i) {
    v4l2_buffer buffer{};
    buffer.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buffer.memory = V4L2_MEMORY_MMAP;
    buffer.index = i;
    if (const int r = Xioctl(VIDIOC_QUERYBUF, &buffer); r < 0) Fail(fmt::format("VIDIOC_QUERYBUF {} failed", i), r);
    void* start = device_->Mmap(nullptr, buffer.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_,
                                static_cast<off_t>(buffer.m.offset));
    if (start == MAP_FAILED) {
      const int error = errno;
      Fail(fmt::format("mmap of buffer {} ({} bytes) failed", i, buffer.length), -error);
    }
    buffers_.push_back(Buffer{start, buffer.length});
  }
  for (std::uint32_t i = 0; i < request.count; ++i) {
    v4l2_buffer buffer{};
    buffer.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buffer.memory = V4L2_MEMORY_MMAP;
    buffer.index = i;
    if (const int r = Xioctl(VIDIOC_QBUF, &buffer); r < 0) Fail(fmt::format("VIDIOC_QBUF {} failed", i), r);
  }
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (const int r = Xioctl(VIDIOC_STREAMON, &type); r < 0) Fail("VIDIOC_STREAMON failed", r);
  streaming_ = true;
}

void V4l2Capture::Close() {
  if (fd_ < 0) return;
  // Teardown after an unplug fails with ENODEV at every step; that is expected.
  if (streaming_) {
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (const int r = Xioctl(VIDIOC_STREAMOFF, &type); r < 0)
      log_->debug("{}: VIDIOC_STREAMOFF: {}", options_.device, ErrnoText(r));
    streaming_ = false;
  }
  for (const Buffer& b : buffers_)
    if (device_->Munmap(b.start, b.length) < 0) log_->debug("{}: munmap: {}", options_.device, std::strerror(errno));
  if (!buffers_.empty()) {
    // Frees the driver's buffers (they must be unmapped first on older kernels).
    v4l2_requestbuffers request{};
    request.count = 0;
    request.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    request.memory = V4L2_MEMORY_MMAP;
    if (const int r = Xioctl(VIDIOC_REQBUFS, &request); r < 0)
      log_->debug("{}: VIDIOC_REQBUFS 0: {}", options_.device, ErrnoText(r));
  }
  buffers_.clear();
  if (device_->Close(fd_) < 0) log_->debug("{}: close: {}", options_.device, std::strerror(errno));
  fd_ = -1;
}

CaptureResult V4l2Capture::Lost(const std::string& why) {
  log_->warn("{}: camera lost: {}; releasing it", options_.device, why);
  Close();
  return CaptureResult::kLost;
}

bool V4l2Capture::Convert(const Buffer& buffer, std::uint32_t bytesused, CapturedFrame* frame) {
  const std::string& dev = options_.device;
  const size_t used = std::min<size_t>(bytesused, buffer.length);
  std::uint64_t suppressed = 0;
  if (pixelformat_ == V4L2_PIX_FMT_MJPEG) {
    cv::Mat decoded;
    if (used > 0) {
      try {
        decoded = DecodeImageBytes(static_cast<const std::uint8_t*>(buffer.start), used, ImageColour::kBgr, dev);
      } catch (const std::exception&) {
        decoded.release();
      }
    }
    if (decoded.empty() || decoded.cols != width_ || decoded.rows != height_) {
      ++stats_.decode_failures;
      if (ShouldLog(&decode_limit_, &suppressed, kWarnIntervalS))
        log_->warn("{}: MJPG frame of {} bytes {} (decode failures so far: {}, {} not logged)", dev, used,
                   decoded.empty()
                       ? "did not decode"
                       : fmt::format("decoded to {}x{}, not {}x{}", decoded.cols, decoded.rows, width_, height_),
                   stats_.decode_failures, suppressed);
      return false;
    }
    frame->image = decoded;
    return true;
  }
  // Uncompressed: the last row need not be padded to bytesperline.
  const size_t needed =
      size_t(bytesperline_) * size_t(height_ - 1) + size_t(width_) * size_t(BytesPerPixel(pixelformat_));
  if (used < needed) {
    ++stats_.error_buffers;
    if (ShouldLog(&error_limit_, &suppressed, kWarnIntervalS))
      log_->warn(
          "{}: short frame: {} bytes, {} expected for {} {}x{}; discarded (bad buffers so far: {}, {} not "
          "logged)",
          dev, bytesused, needed, fourcc(), width_, height_, stats_.error_buffers, suppressed);
    return false;
  }
  // A fresh Mat per frame: the caller may keep the previous one.
  switch (pixelformat_) {
    case V4L2_PIX_FMT_GREY:
      frame->image = cv::Mat(height_, width_, CV_8UC1, buffer.start, bytesperline_).clone();
      return true;
    case V4L2_PIX_FMT_Y16:  // little-endian, as the host
      frame->image = cv::Mat(height_, width_, CV_16UC1, buffer.start, bytesperline_).clone();
      return true;
    case V4L2_PIX_FMT_YUYV: {
      cv::Mat bgr;
      cv::cvtColor(cv::Mat(height_, width_, CV_8UC2, buffer.start, bytesperline_), bgr, cv::COLOR_YUV2BGR_YUYV);
      frame->image = bgr;
      return true;
    }
    default: return false;  // NegotiateFormat admits only decodable formats
  }
}

CaptureResult V4l2Capture::Read(CapturedFrame* frame, const std::atomic<bool>& stop) {
  if (stop) return CaptureResult::kStopped;
  if (fd_ < 0) return CaptureResult::kLost;
  const std::string& dev = options_.device;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(options_.timeout_ms);
  for (;;) {
    if (stop) return CaptureResult::kStopped;
    const auto remaining_ms =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()).count();
    if (remaining_ms <= 0) {
      ++stats_.timeouts;
      return Lost(fmt::format("no frame for {} ms", options_.timeout_ms));
    }
    pollfd pfd{fd_, POLLIN, 0};
    const int ready = device_->Poll(&pfd, 1, static_cast<int>(std::min<long long>(remaining_ms, kPollSliceMs)));
    if (ready < 0) {
      const int error = errno;
      if (error == EINTR) continue;
      return Lost(std::string("poll failed: ") + std::strerror(error));
    }
    if (ready == 0) continue;
    if (pfd.revents & (POLLERR | POLLHUP | POLLNVAL)) {
      std::string events;
      for (const auto& [bit, name] : {std::pair{POLLERR, "POLLERR"}, {POLLHUP, "POLLHUP"}, {POLLNVAL, "POLLNVAL"}})
        if (pfd.revents & bit) events += (events.empty() ? "" : "|") + std::string(name);
      return Lost("poll reported " + events + " (unplugged?)");
    }
    if (!(pfd.revents & POLLIN)) continue;

    v4l2_buffer buffer{};
    buffer.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buffer.memory = V4L2_MEMORY_MMAP;
    const int r = Xioctl(VIDIOC_DQBUF, &buffer);
    if (r == -EAGAIN) continue;  // woken, but the buffer is not there (yet)
    if (r < 0) return Lost("VIDIOC_DQBUF failed: " + ErrnoText(r));
    if (buffer.index >= buffers_.size())
      return Lost(fmt::format("VIDIOC_DQBUF returned buffer {} of {}", buffer.index, buffers_.size()));

    std::uint64_t suppressed = 0;
    if (have_sequence_) {
      const std::uint32_t gap = SequenceGap(last_dequeued_sequence_, buffer.sequence);
      if (gap > 0) {
        stats_.dropped += gap;
        if (ShouldLog(&drop_limit_, &suppressed, kWarnIntervalS))
          log_->warn("{}: {} frame(s) dropped before sequence {} (dropped so far: {}, {} warnings not logged)", dev,
                     gap, buffer.sequence, stats_.dropped, suppressed);
      }
    }
    have_sequence_ = true;
    last_dequeued_sequence_ = buffer.sequence;

    bool ok = false;
    if (buffer.flags & V4L2_BUF_FLAG_ERROR) {
      ++stats_.error_buffers;
      if (ShouldLog(&error_limit_, &suppressed, kWarnIntervalS))
        log_->warn(
            "{}: buffer with V4L2_BUF_FLAG_ERROR (sequence {}); discarded (bad buffers so far: {}, {} not "
            "logged)",
            dev, buffer.sequence, stats_.error_buffers, suppressed);
    } else {
      ok = Convert(buffers_[buffer.index], buffer.bytesused, frame);
    }

    // Back to the driver whatever happened to its contents.
    v4l2_buffer requeue{};
    requeue.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    requeue.memory = V4L2_MEMORY_MMAP;
    requeue.index = buffer.index;
    if (const int q = Xioctl(VIDIOC_QBUF, &requeue); q < 0) {
      // After an unplug the next poll reports it; a frame already copied is still good.
      if (!ok && (q == -ENODEV || q == -EIO)) return Lost("VIDIOC_QBUF failed: " + ErrnoText(q));
      log_->warn("{}: VIDIOC_QBUF {} failed: {}", dev, buffer.index, ErrnoText(q));
    }
    if (!ok) return CaptureResult::kRetry;

    if (!warned_timestamp_ && (buffer.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) != V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC) {
      warned_timestamp_ = true;
      log_->warn("{}: buffer timestamps are not CLOCK_MONOTONIC (flags 0x{:x})", dev, buffer.flags);
    }
    frame->timestamp_s = double(buffer.timestamp.tv_sec) + 1e-6 * double(buffer.timestamp.tv_usec);
    frame->sequence = buffer.sequence;
    frame->dropped_before = have_delivered_ ? SequenceGap(last_delivered_sequence_, buffer.sequence) : 0;
    have_delivered_ = true;
    last_delivered_sequence_ = buffer.sequence;
    ++stats_.frames;
    log_->debug("{}: frame {} t={:.6f} s, {} bytes", dev, buffer.sequence, frame->timestamp_s, buffer.bytesused);
    return CaptureResult::kFrame;
  }
}

bool V4l2Capture::Reconnect(const std::atomic<bool>& stop) {
  reconnect_limit_ = RateLimit{};  // the first failure of each outage is always logged
  double delay_s = options_.reconnect_initial_s;
  for (int attempt = 1;; ++attempt) {
    // Sleep first: straight after an unplug the node is gone or half-torn-down.
    const double wake_s = NowS() + delay_s;
    for (double left_s = delay_s; left_s > 0; left_s = wake_s - NowS()) {
      if (stop) return false;
      std::this_thread::sleep_for(std::chrono::duration<double>(std::min(left_s, kSleepSliceS)));
    }
    if (stop) return false;
    try {
      Open();
      ++stats_.reconnects;
      log_->info("{}: reconnected after {} attempt(s)", options_.device, attempt);
      return true;
    } catch (const std::exception& e) {
      delay_s = std::min(2 * delay_s, options_.reconnect_max_s);
      std::string why = e.what();
      if (why.rfind(options_.device + ": ", 0) == 0) why.erase(0, options_.device.size() + 2);
      std::uint64_t suppressed = 0;
      if (ShouldLog(&reconnect_limit_, &suppressed, kReconnectWarnIntervalS))
        log_->warn("{}: reconnect attempt {} failed: {}; next in {:.3g} s ({} failures not logged)", options_.device,
                   attempt, why, delay_s, suppressed);
      else
        log_->debug("{}: reconnect attempt {} failed: {}", options_.device, attempt, why);
    }
  }
}

std::string V4l2Capture::fourcc() const { return pixelformat_ ? FourccToString(pixelformat_) : std::string(); }

std::string V4l2Capture::Describe() const {
  std::string s = fmt::format("{}: {} {}x{} @ {} fps, {} buffers", options_.device, fourcc(), width_, height_,
                              fps_ > 0 ? fmt::format("{:.6g}", fps_) : std::string("unknown"), buffers_.size());
  s += "; controls:";
  if (applied_.empty()) s += " none set";
  for (size_t i = 0; i < applied_.size(); ++i)
    s += fmt::format("{} {} (0x{:08x}) = {}", i ? "," : "", applied_[i].name, applied_[i].id, applied_[i].value);
  return s;
}

}  // namespace umbra
