// The append-only event log that survives a full disk and rotation, and rate-limited warnings.
#include "daemon/outputs.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <stdexcept>
#include <system_error>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "io/atomic_file.h"
#include "daemon/outputs_internal.h"

namespace umbra {

using outputs_internal::HasEndFields;
using outputs_internal::HasMessage;
using outputs_internal::JsonObject;
using outputs_internal::Log;
using outputs_internal::ShortNumberOrEmpty;
using outputs_internal::SignName;
using outputs_internal::SuppressedSuffix;
namespace fs = std::filesystem;

// ---------------------------------------------------------------------------
// RateLimitedLog
// ---------------------------------------------------------------------------

RateLimitedLog::RateLimitedLog(double interval_s) : interval_s_(interval_s) {}

bool RateLimitedLog::ShouldLog(const std::string& key, long* suppressed) {
  const std::chrono::steady_clock::time_point now = std::chrono::steady_clock::now();
  std::lock_guard<std::mutex> lock(mutex_);
  auto [it, inserted] = entries_.try_emplace(key);
  Entry& entry = it->second;
  const bool due = inserted || !(interval_s_ > 0) ||
                   std::chrono::duration<double>(now - entry.last).count() >= interval_s_;
  if (!due) {
    ++entry.suppressed;
    return false;
  }
  if (suppressed) *suppressed = entry.suppressed;
  entry.suppressed = 0;
  entry.last = now;
  return true;
}

// ---------------------------------------------------------------------------
// EventLog
// ---------------------------------------------------------------------------

EventLog::EventLog(std::string path, bool sync, std::size_t max_pending)
    : path_(std::move(path)), sync_(sync), max_pending_(std::max<std::size_t>(max_pending, 1)), rate_(10) {
  std::lock_guard<std::mutex> lock(mutex_);
  // Open now so that a bad path shows at start-up; a failure is not fatal
  // (the disk may be full for a while), the first Append retries.
  EnsureOpenLocked();
}

EventLog::~EventLog() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!queue_.empty()) FlushLocked();
  if (!queue_.empty())
    Log()->error("event log '{}': {} event line(s) could not be written and are lost", path_, queue_.size());
  CloseLocked();
}

bool EventLog::Append(const DaemonEvent& e) { return AppendLine(EventToJson(e)); }

bool EventLog::AppendLine(const std::string& line) {
  std::string text = line;
  // One event, one line: a stray newline would split it into two invalid ones.
  std::replace(text.begin(), text.end(), '\n', ' ');
  text += '\n';
  std::lock_guard<std::mutex> lock(mutex_);
  queue_.push_back(std::move(text));
  const bool written = FlushLocked();
  while (queue_.size() > max_pending_) {
    // Keep a half-written front line: its rest must follow what is in the file.
    const std::size_t victim = (front_written_ > 0 && queue_.size() > 1) ? 1 : 0;
    if (victim == 0) front_written_ = 0;
    std::string lost = std::move(queue_[victim]);
    queue_.erase(queue_.begin() + static_cast<std::ptrdiff_t>(victim));
    ++dropped_;
    if (!lost.empty() && lost.back() == '\n') lost.pop_back();
    // Never rate-limited: the journal is this line's only copy now.
    Log()->error("event log '{}': queue full ({} lines), the oldest unwritten event line is not kept; it was: {}",
                 path_, max_pending_, lost);
    long suppressed = 0;
    if (rate_.ShouldLog("dropped", &suppressed))
      Log()->error("event log '{}': {} event line(s) only in the journal so far{}", path_, dropped_,
                   SuppressedSuffix(suppressed));
  }
  return written;
}

bool EventLog::Flush() {
  std::lock_guard<std::mutex> lock(mutex_);
  return FlushLocked();
}

std::size_t EventLog::pending() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return queue_.size();
}

long EventLog::dropped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return dropped_;
}

long EventLog::torn_tails_dropped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return torn_tails_dropped_;
}

long EventLog::written() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return written_;
}

bool EventLog::EnsureOpenLocked() {
  if (fd_ >= 0) {
    struct stat st;
    if (::stat(path_.c_str(), &st) == 0 && st.st_dev == dev_ && st.st_ino == ino_) return true;
    // Rotated, removed or replaced: continue in the file now at the path.
    CloseLocked();
  }
  const fs::path parent = fs::path(path_).parent_path();
  if (!parent.empty()) {
    std::error_code ignored;  // open() below reports the real problem
    fs::create_directories(parent, ignored);
  }
  // Read access too: the torn-tail check reads the last bytes back.
  const int fd = ::open(path_.c_str(), O_RDWR | O_APPEND | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    ReportErrorLocked("open", errno);
    return false;
  }
  struct stat st;
  if (::fstat(fd, &st) == 0) {
    // A line half-written into another file is written whole into this one.
    if ((st.st_dev != dev_ || st.st_ino != ino_) && front_written_ > 0) front_written_ = 0;
    dev_ = st.st_dev;
    ino_ = st.st_ino;
    // A tail without its '\n' that is not our own half-written line (a crash
    // mid-write): cut it so that the next line does not fuse with it.
    if (front_written_ == 0 && S_ISREG(st.st_mode) && st.st_size > 0) DropTornTail(fd, st.st_size);
  }
  fd_ = fd;
  return true;
}

void EventLog::DropTornTail(int fd, off_t size) {
  char last = '\n';
  if (::pread(fd, &last, 1, size - 1) != 1 || last == '\n') return;
  // Back to the last '\n' (or the start of the file), in blocks.
  off_t keep = 0;
  char block[4096];
  for (off_t end = size; end > 0 && keep == 0;) {
    const off_t begin = std::max<off_t>(0, end - static_cast<off_t>(sizeof block));
    const ssize_t n = ::pread(fd, block, static_cast<std::size_t>(end - begin), begin);
    if (n != end - begin) {
      ReportErrorLocked("read of the torn last line", n < 0 ? errno : EIO);
      return;
    }
    for (ssize_t i = n - 1; i >= 0; --i)
      if (block[i] == '\n') {
        keep = begin + i + 1;
        break;
      }
    end = begin;
  }
  if (::ftruncate(fd, keep) != 0) {
    ReportErrorLocked("truncation of the torn last line", errno);
    return;
  }
  ++torn_tails_dropped_;
  Log()->warn("event log '{}': the last line was cut short (a crash mid-write?); dropped its {} byte(s)", path_,
              static_cast<long long>(size - keep));
}

void EventLog::CloseLocked() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

void EventLog::ReportErrorLocked(const char* what, int err) {
  failing_ = true;
  long suppressed = 0;
  if (rate_.ShouldLog(what, &suppressed))
    Log()->error("event log '{}': {} failed: {}; {} event line(s) queued in memory, retried on every append{}", path_, what,
                 std::strerror(err), queue_.size(), SuppressedSuffix(suppressed));
}

bool EventLog::FlushLocked() {
  long flushed = 0;
  while (!queue_.empty()) {
    if (!EnsureOpenLocked()) return false;
    const std::string& line = queue_.front();
    const ssize_t n = ::write(fd_, line.data() + front_written_, line.size() - front_written_);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      ReportErrorLocked("write", n < 0 ? errno : EIO);
      // Closed so that the next attempt reopens the path (space freed,
      // filesystem remounted, file replaced).
      CloseLocked();
      return false;
    }
    front_written_ += static_cast<std::size_t>(n);
    if (front_written_ < line.size()) continue;  // partial write: the rest, or the error, comes next
    if (sync_ && ::fdatasync(fd_) != 0) {
      // The bytes are in the file already; writing them again would duplicate.
      ReportErrorLocked("fdatasync", errno);
    }
    queue_.pop_front();
    front_written_ = 0;
    ++written_;
    ++flushed;
  }
  if (failing_) {
    failing_ = false;
    Log()->info("event log '{}': writable again, {} queued event line(s) written", path_, flushed);
  }
  return true;
}

// ---------------------------------------------------------------------------
// Reading an event log back (a daemon starting on its predecessor's file)
// ---------------------------------------------------------------------------

namespace {

// The raw JSON text of `key`'s value in one of our own lines (a string
// literal with its quotes, a number, null), or "" if the key is absent. Our
// writer puts no spaces and escapes quotes, so a scan is enough.
std::string RawValue(const std::string& line, const std::string& key) {
  const std::string pattern = "\"" + key + "\":";
  std::size_t at = 0;
  while ((at = line.find(pattern, at)) != std::string::npos) {
    // A key follows '{' or ','; anything else is inside a string value.
    if (at > 0 && (line[at - 1] == '{' || line[at - 1] == ',')) break;
    at += pattern.size();
  }
  if (at == std::string::npos) return "";
  std::size_t begin = at + pattern.size(), end = begin;
  if (begin < line.size() && line[begin] == '"') {
    for (end = begin + 1; end < line.size() && line[end] != '"'; ++end)
      if (line[end] == '\\') ++end;
    ++end;
  } else {
    while (end < line.size() && line[end] != ',' && line[end] != '}') ++end;
  }
  return end <= line.size() ? line.substr(begin, end - begin) : "";
}

// A string value without its quotes (our fields here need no unescaping).
std::string TextValue(const std::string& line, const std::string& key) {
  const std::string raw = RawValue(line, key);
  return raw.size() >= 2 && raw.front() == '"' ? raw.substr(1, raw.size() - 2) : "";
}

double NumberValue(const std::string& line, const std::string& key) {
  const std::string raw = RawValue(line, key);
  if (raw.empty() || raw == "null") return std::numeric_limits<double>::quiet_NaN();
  char* end = nullptr;
  const double v = std::strtod(raw.c_str(), &end);
  return end && *end == '\0' ? v : std::numeric_limits<double>::quiet_NaN();
}

// A whole number in [0, 2^53] (the integers a JSON number holds exactly),
// as the log writes ids and frame numbers. Anything else is not our line:
// converting it to long could overflow (undefined), and an id near LONG_MAX
// would overflow the ids that continue after it.
bool IsCount(double v) { return v >= 0 && v <= 9007199254740992.0 && v == std::floor(v); }

}  // namespace

EventLogHistory ReadEventLogHistory(const std::string& path, const std::string& camera) {
  EventLogHistory history;
  std::error_code error;
  // Not a device (/dev/full reads zeros forever), a FIFO or a directory.
  if (!fs::is_regular_file(path, error)) return history;
  std::ifstream in(path, std::ios::binary);
  const std::string camera_json = JsonString(camera);
  std::vector<std::pair<std::string, long>> order;  // (run, id) of open events, in start order
  std::map<std::pair<std::string, long>, DaemonEvent> open;
  std::string line;
  while (std::getline(in, line)) {
    const std::string type = TextValue(line, "type");
    if (!IsOccluderEvent(type) || RawValue(line, "camera") != camera_json) continue;
    const double id_value = NumberValue(line, "id");
    if (!IsCount(id_value)) continue;
    const long id = static_cast<long>(id_value);
    history.last_id = std::max(history.last_id, id);
    const std::pair<std::string, long> key{TextValue(line, "run"), id};
    if (type == "end") {
      open.erase(key);
      continue;
    }
    DaemonEvent e;
    e.type = type;
    e.id = id;
    e.camera = camera;
    e.run = key.first;
    const double frame = NumberValue(line, "frame");
    e.frame = IsCount(frame) ? static_cast<long>(frame) : -1;
    e.monotonic_s = NumberValue(line, "monotonic_s");
    e.azimuth_deg = NumberValue(line, "azimuth_deg");
    e.elevation_deg = NumberValue(line, "elevation_deg");
    e.extent_deg = NumberValue(line, "extent_deg");
    const std::string sign = TextValue(line, "sign");
    e.sign = sign == "blocked" ? -1 : sign == "revealed" ? 1 : 0;
    e.score = NumberValue(line, "score");
    e.scale_deg = NumberValue(line, "scale_deg");
    if (open.count(key) == 0) order.push_back(key);
    open[key] = std::move(e);
  }
  for (const auto& key : order) {
    auto it = open.find(key);
    if (it == open.end()) continue;
    history.open.push_back(std::move(it->second));
    open.erase(it);
  }
  return history;
}

std::string NewRunId() {
  static std::mutex mutex;
  static std::mt19937_64 generator = [] {
    std::random_device device;
    std::seed_seq seed{device(), device(), device(), device(),
                       static_cast<unsigned>(std::chrono::system_clock::now().time_since_epoch().count()),
                       static_cast<unsigned>(::getpid())};
    return std::mt19937_64(seed);
  }();
  std::lock_guard<std::mutex> lock(mutex);
  char text[17];
  std::snprintf(text, sizeof text, "%016llx", static_cast<unsigned long long>(generator()));
  return text;
}

}  // namespace umbra
