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
#include <stdexcept>
#include <system_error>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "io/atomic_file.h"

extern char** environ;

namespace umbra {
namespace {

namespace fs = std::filesystem;

std::shared_ptr<spdlog::logger> Log();


std::string SuppressedSuffix(long suppressed) {
  return suppressed > 0 ? " (" + std::to_string(suppressed) + " similar suppressed)" : std::string();
}

bool HasEndFields(const std::string& type) { return type == "end"; }

bool HasMessage(const DaemonEvent& e) {
  if (e.type == "camera_lost" || e.type == "camera_found" || e.type == "rebaseline" || e.type == "camera_moved")
    return true;
  // An unknown type still carries its reason if it has one; occluder events never do.
  return !IsOccluderEvent(e.type) && !e.message.empty();
}

const char* SignName(int sign) { return sign < 0 ? "blocked" : sign > 0 ? "revealed" : nullptr; }

// Length of the well-formed UTF-8 sequence at s[i] (RFC 3629: no overlongs,
// no surrogates, <= U+10FFFF), or 0 if it is not one.
std::size_t Utf8SequenceLength(const std::string& s, std::size_t i) {
  const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char c = byte(i);
  std::size_t n;
  unsigned char lo = 0x80, hi = 0xBF;  // allowed range of the second byte
  if (c < 0x80) return 1;
  if (c >= 0xC2 && c <= 0xDF) {
    n = 2;
  } else if (c >= 0xE0 && c <= 0xEF) {
    n = 3;
    if (c == 0xE0) lo = 0xA0;
    if (c == 0xED) hi = 0x9F;
  } else if (c >= 0xF0 && c <= 0xF4) {
    n = 4;
    if (c == 0xF0) lo = 0x90;
    if (c == 0xF4) hi = 0x8F;
  } else {
    return 0;
  }
  if (i + n > s.size()) return 0;
  if (byte(i + 1) < lo || byte(i + 1) > hi) return 0;
  for (std::size_t k = 2; k < n; ++k)
    if (byte(i + k) < 0x80 || byte(i + k) > 0xBF) return 0;
  return n;
}

// Builds one JSON object, keys in insertion order.
class JsonObject {
 public:
  JsonObject& Str(const char* key, const std::string& value) { return Raw(key, JsonString(value)); }
  JsonObject& Num(const char* key, double value) { return Raw(key, JsonNumber(value)); }
  JsonObject& Int(const char* key, long long value) { return Raw(key, std::to_string(value)); }
  JsonObject& Null(const char* key) { return Raw(key, "null"); }
  JsonObject& Raw(const char* key, const std::string& json) {
    out_ += first_ ? "" : ",";
    first_ = false;
    out_ += JsonString(key);
    out_ += ':';
    out_ += json;
    return *this;
  }
  std::string Done() { return out_ + "}"; }

 private:
  std::string out_ = "{";
  bool first_ = true;
};

// Howard Hinnant's civil_from_days: days since 1970-01-01 -> (y, m, d),
// proleptic Gregorian; exact for the whole range used here, unlike gmtime_r
// whose time_t range and error handling vary.
void CivilFromDays(long long z, long long* y, unsigned* m, unsigned* d) {
  z += 719468;
  const long long era = (z >= 0 ? z : z - 146096) / 146097;
  const unsigned doe = static_cast<unsigned>(z - era * 146097);
  const unsigned yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
  const unsigned doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
  const unsigned mp = (5 * doy + 2) / 153;
  *d = doy - (153 * mp + 2) / 5 + 1;
  *m = mp < 10 ? mp + 3 : mp - 9;
  *y = static_cast<long long>(yoe) + era * 400 + (*m <= 2 ? 1 : 0);
}

long long FloorDiv(long long a, long long b) { return a / b - ((a % b != 0) && ((a < 0) != (b < 0)) ? 1 : 0); }

std::string ShortNumberOrEmpty(double v) { return std::isfinite(v) ? JsonNumber(v) : std::string(); }

}  // namespace



// ---------------------------------------------------------------------------
// JSON
// ---------------------------------------------------------------------------

bool IsOccluderEvent(const std::string& type) { return type == "start" || type == "update" || type == "end"; }

std::string JsonNumber(double v) {
  if (!std::isfinite(v)) return "null";
  char buffer[64];
  const std::to_chars_result r = std::to_chars(buffer, buffer + sizeof(buffer), v);
  return std::string(buffer, r.ptr);
}

std::string JsonString(const std::string& s) {
  std::string out;
  out.reserve(s.size() + 2);
  out += '"';
  for (std::size_t i = 0; i < s.size();) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c == '"' || c == '\\') {
      out += '\\';
      out += static_cast<char>(c);
      ++i;
    } else if (c < 0x20) {
      switch (c) {
        case '\n': out += "\\n"; break;
        case '\r': out += "\\r"; break;
        case '\t': out += "\\t"; break;
        case '\b': out += "\\b"; break;
        case '\f': out += "\\f"; break;
        default: {
          char escaped[8];
          std::snprintf(escaped, sizeof(escaped), "\\u%04x", c);
          out += escaped;
        }
      }
      ++i;
    } else if (c < 0x80) {
      out += static_cast<char>(c);
      ++i;
    } else {
      const std::size_t n = Utf8SequenceLength(s, i);
      if (n == 0) {
        out += "\\ufffd";
        ++i;
      } else {
        out.append(s, i, n);
        i += n;
      }
    }
  }
  out += '"';
  return out;
}

std::string IsoTimeUtc(double unix_seconds) {
  // Years 0000..9999 only: ISO 8601 basic four-digit years.
  constexpr double kMin = -62167219200.0;  // 0000-01-01T00:00:00Z
  constexpr double kMax = 253402300800.0;  // 10000-01-01T00:00:00Z
  if (!std::isfinite(unix_seconds) || unix_seconds < kMin || unix_seconds >= kMax) return "";
  const long long total_ms = std::llround(unix_seconds * 1000.0);
  if (total_ms >= static_cast<long long>(kMax) * 1000) return "";  // rounded up past 9999-12-31T23:59:59.999
  const long long seconds = FloorDiv(total_ms, 1000);
  const int ms = static_cast<int>(total_ms - seconds * 1000);
  const long long days = FloorDiv(seconds, 86400);
  const int second_of_day = static_cast<int>(seconds - days * 86400);
  long long year;
  unsigned month, day;
  CivilFromDays(days, &year, &month, &day);
  char buffer[64];  // ample: GCC cannot see the ranges are bounded
  std::snprintf(buffer, sizeof(buffer), "%04lld-%02u-%02uT%02d:%02d:%02d.%03dZ", year, month, day,
                second_of_day / 3600, second_of_day / 60 % 60, second_of_day % 60, ms);
  return buffer;
}

std::string EventToJson(const DaemonEvent& e) {
  JsonObject json;
  json.Str("type", e.type);
  const bool occluder = IsOccluderEvent(e.type);
  if (occluder) json.Int("id", e.id);
  json.Str("camera", e.camera);
  if (e.frame >= 0) {
    json.Int("frame", e.frame);
  } else {
    json.Null("frame");
  }
  const std::string time = IsoTimeUtc(e.wall_time);
  if (time.empty()) {
    json.Null("time");
  } else {
    json.Str("time", time);
  }
  json.Num("monotonic_s", e.monotonic_s);
  if (occluder) {
    json.Num("azimuth_deg", e.azimuth_deg).Num("elevation_deg", e.elevation_deg).Num("extent_deg", e.extent_deg);
    const char* sign = SignName(e.sign);
    if (sign) {
      json.Str("sign", sign);
    } else {
      json.Null("sign");
    }
    json.Num("score", e.score);
  }
  if (HasEndFields(e.type)) {
    json.Num("duration_s", e.duration_s)
        .Num("peak_score", e.peak_score)
        .Num("peak_azimuth_deg", e.peak_azimuth_deg)
        .Num("peak_elevation_deg", e.peak_elevation_deg);
  }
  if (HasMessage(e)) json.Str("message", e.message);
  return json.Done();
}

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
    queue_.erase(queue_.begin() + static_cast<std::ptrdiff_t>(victim));
    ++dropped_;
    long suppressed = 0;
    if (rate_.ShouldLog("dropped", &suppressed))
      Log()->error("event log '{}': queue full ({} lines), dropped the oldest unwritten event line ({} dropped so far){}",
                   path_, max_pending_, dropped_, SuppressedSuffix(suppressed));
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
  const int fd = ::open(path_.c_str(), O_WRONLY | O_APPEND | O_CREAT | O_CLOEXEC, 0644);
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
  }
  fd_ = fd;
  return true;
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
// MapStore
// ---------------------------------------------------------------------------

std::string RetentionOptions::Check() const {
  std::string errors;
  if (max_files < 1) errors += "retention max_files must be >= 1, got " + std::to_string(max_files) + "\n";
  if (max_bytes < 0) errors += "retention max_bytes must be >= 0, got " + std::to_string(max_bytes) + "\n";
  return errors;
}

MapStore::MapStore(std::string dir, RetentionOptions options) : dir_(std::move(dir)), options_(options), rate_(10) {
  const std::string errors = options_.Check();
  if (!errors.empty()) throw std::invalid_argument("map store '" + dir_ + "': " + errors);
  std::error_code ec;
  fs::create_directories(dir_, ec);
  if (ec) throw std::runtime_error("map store: cannot create directory '" + dir_ + "': " + ec.message());
  canonical_dir_ = fs::canonical(dir_, ec).string();
  if (ec) throw std::runtime_error("map store: cannot resolve directory '" + dir_ + "': " + ec.message());
  std::lock_guard<std::mutex> lock(mutex_);
  LoadManifestLocked();
  EnforceLocked();
  if (manifest_dirty_) SaveManifestLocked();
}

std::string MapStore::manifest_path() const { return (fs::path(canonical_dir_) / kManifestName).string(); }

std::string MapStore::RelativeInside(const std::string& path) const {
  const fs::path p(path);
  const fs::path name = p.filename();
  if (name.empty() || name == "." || name == "..") return "";
  fs::path parent = p.parent_path();
  if (parent.empty()) parent = ".";
  // The parent is resolved (symlinks too), the file name is not: a symlink
  // named inside dir is managed as itself, never as what it points to.
  std::error_code ec;
  const fs::path resolved_parent = fs::weakly_canonical(fs::absolute(parent, ec), ec);
  if (ec) return "";
  const fs::path relative = (resolved_parent / name).lexically_relative(canonical_dir_);
  if (relative.empty() || relative == ".") return "";
  if (*relative.begin() == "..") return "";
  return relative.string();
}

void MapStore::LoadManifestLocked() {
  std::ifstream in(manifest_path());
  if (!in) return;  // first start
  std::string line;
  long line_number = 0;
  std::map<std::string, std::size_t> index;  // relative -> position in entries_
  while (std::getline(in, line)) {
    ++line_number;
    if (line.empty() || line[0] == '#') continue;
    const std::size_t space = line.find(' ');
    long long size = -1;
    std::string relative;
    if (space != std::string::npos && space > 0) {
      const std::from_chars_result r = std::from_chars(line.data(), line.data() + space, size);
      if (r.ec != std::errc() || r.ptr != line.data() + space) size = -1;
      relative = line.substr(space + 1);
    }
    const fs::path rel(relative);
    bool safe = size >= 0 && !relative.empty() && rel.is_relative();
    for (const fs::path& part : rel)
      if (part == "..") safe = false;
    if (safe) safe = RelativeInside((fs::path(canonical_dir_) / rel).string()) == rel.lexically_normal().string();
    if (!safe) {
      Log()->warn("map store '{}': ignoring malformed manifest line {}: '{}'", dir_, line_number, line);
      manifest_dirty_ = true;
      continue;
    }
    std::error_code ec;
    const fs::path full = fs::path(canonical_dir_) / rel;
    const fs::file_status status = fs::symlink_status(full, ec);
    if (ec || !fs::is_regular_file(status)) {
      manifest_dirty_ = true;  // gone: forget it
      continue;
    }
    const std::uintmax_t actual = fs::file_size(full, ec);
    if (ec || static_cast<long long>(actual) != size) {
      Log()->warn("map store '{}': '{}' changed size since it was written ({} -> {} bytes); no longer managed",
                  dir_, relative, size, ec ? -1LL : static_cast<long long>(actual));
      manifest_dirty_ = true;
      continue;
    }
    const std::string key = rel.lexically_normal().string();
    auto it = index.find(key);
    if (it != index.end()) {  // duplicate line: the later one wins
      bytes_ -= entries_[it->second].size;
      entries_[it->second].size = -1;  // tombstone, removed below
      manifest_dirty_ = true;
    }
    index[key] = entries_.size();
    entries_.push_back({key, size});
    bytes_ += size;
  }
  entries_.erase(std::remove_if(entries_.begin(), entries_.end(), [](const Entry& e) { return e.size < 0; }),
                 entries_.end());
  Log()->info("map store '{}': {} map file(s), {} bytes managed from the manifest", dir_, entries_.size(), bytes_);
}

void MapStore::EnforceLocked() {
  // The newest file always stays: it was just written and is what a user
  // looking at the directory wants to see.
  while (entries_.size() > 1 &&
         (static_cast<long>(entries_.size()) > options_.max_files || bytes_ > options_.max_bytes)) {
    const Entry oldest = entries_.front();
    entries_.pop_front();
    bytes_ -= oldest.size;
    manifest_dirty_ = true;
    const fs::path full = fs::path(canonical_dir_) / oldest.relative;
    std::error_code ec;
    const fs::file_status status = fs::symlink_status(full, ec);
    if (ec || !fs::exists(status)) continue;  // already gone
    if (!fs::is_regular_file(status)) {
      Log()->warn("map store '{}': '{}' is no longer a regular file; not deleting it", dir_, oldest.relative);
      continue;
    }
    const std::uintmax_t actual = fs::file_size(full, ec);
    if (ec || static_cast<long long>(actual) != oldest.size) {
      Log()->warn("map store '{}': '{}' changed size since it was written; not deleting it", dir_, oldest.relative);
      continue;
    }
    if (!fs::remove(full, ec) || ec) {
      long suppressed = 0;
      if (rate_.ShouldLog("remove", &suppressed))
        Log()->error("map store '{}': cannot delete '{}': {}{}", dir_, oldest.relative,
                     ec ? ec.message() : std::string("not found"), SuppressedSuffix(suppressed));
      continue;
    }
    ++deleted_;
    Log()->debug("map store '{}': deleted '{}' ({} bytes)", dir_, oldest.relative, oldest.size);
  }
}

void MapStore::SaveManifestLocked() {
  std::string text = "# umbrad manifest v1: SIZE RELATIVE_PATH, oldest first; only these files are ever deleted\n";
  for (const Entry& e : entries_) text += std::to_string(e.size) + " " + e.relative + "\n";
  try {
    WriteFileAtomically(manifest_path(), text.data(), text.size());
    manifest_dirty_ = false;
  } catch (const std::exception& error) {
    // Kept dirty: the next Add writes it again.
    long suppressed = 0;
    if (rate_.ShouldLog("manifest", &suppressed))
      Log()->error("map store '{}': cannot write the manifest: {}{}", dir_, error.what(), SuppressedSuffix(suppressed));
  }
}

void MapStore::Add(const std::string& path) {
  try {
    const std::string relative = RelativeInside(path);
    std::lock_guard<std::mutex> lock(mutex_);
    if (relative.empty() || relative.find('\n') != std::string::npos) {
      Log()->warn("map store '{}': refusing '{}': not a file inside the directory", dir_, path);
      return;
    }
    const std::string manifest = kManifestName;
    if (relative == manifest || relative == manifest + ".tmp") {
      Log()->warn("map store '{}': refusing to manage its own manifest", dir_);
      return;
    }
    const fs::path full = fs::path(canonical_dir_) / relative;
    std::error_code ec;
    if (!fs::is_regular_file(fs::symlink_status(full, ec)) || ec) {
      Log()->warn("map store '{}': refusing '{}': not an existing regular file", dir_, path);
      return;
    }
    const long long size = static_cast<long long>(fs::file_size(full, ec));
    if (ec) {
      Log()->warn("map store '{}': refusing '{}': {}", dir_, path, ec.message());
      return;
    }
    for (auto it = entries_.begin(); it != entries_.end(); ++it) {
      if (it->relative == relative) {
        bytes_ -= it->size;
        entries_.erase(it);
        break;
      }
    }
    entries_.push_back({relative, size});
    bytes_ += size;
    EnforceLocked();
    SaveManifestLocked();
  } catch (const std::exception& error) {
    // Add runs in the frame loop: report, never throw.
    Log()->error("map store '{}': recording '{}' failed: {}", dir_, path, error.what());
  }
}

long MapStore::files() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<long>(entries_.size());
}

long long MapStore::bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return bytes_;
}

long MapStore::deleted() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return deleted_;
}

// ---------------------------------------------------------------------------
// HookRunner
// ---------------------------------------------------------------------------

namespace {

constexpr double kKillAfterTermS = 2.0;
// How long the destructor waits for SIGKILLed hooks to be reaped before it
// gives up (a process stuck in the kernel cannot be waited for forever).
constexpr double kReapAfterKillS = 5.0;
// Reaper poll period while hooks run: bounds timeout accuracy and exit latency.
constexpr std::chrono::milliseconds kReapPoll{10};

const char* const kEnvironmentNames[] = {
    "UMBRA_EVENT_TYPE",  "UMBRA_EVENT_ID",      "UMBRA_CAMERA",     "UMBRA_FRAME",      "UMBRA_TIME",
    "UMBRA_MONOTONIC_S", "UMBRA_AZIMUTH_DEG",   "UMBRA_ELEVATION_DEG", "UMBRA_EXTENT_DEG", "UMBRA_SIGN",
    "UMBRA_SCORE",       "UMBRA_DURATION_S",    "UMBRA_PEAK_SCORE", "UMBRA_MESSAGE",    "UMBRA_EVENT_JSON",
};

bool IsOwnEnvironmentEntry(const char* entry) {
  for (const char* name : kEnvironmentNames) {
    const std::size_t n = std::strlen(name);
    if (std::strncmp(entry, name, n) == 0 && entry[n] == '=') return true;
  }
  return false;
}

// Signal the hook's process group (it is the leader: POSIX_SPAWN_SETPGROUP),
// so that children a script started go too; the pid itself as a fallback.
void SignalHook(pid_t pid, int signal) {
  if (::kill(-pid, signal) != 0) ::kill(pid, signal);
}

}  // namespace

std::string HookOptions::Check() const {
  std::string errors;
  if (!(timeout_s > 0) || !std::isfinite(timeout_s))
    errors += "hook timeout_s must be a finite number > 0, got " + JsonNumber(timeout_s) + "\n";
  if (max_running < 1) errors += "hook max_running must be >= 1, got " + std::to_string(max_running) + "\n";
  return errors;
}

std::vector<std::string> HookRunner::EventEnvironment(const DaemonEvent& e) {
  const bool occluder = IsOccluderEvent(e.type);
  const bool end = HasEndFields(e.type);
  const char* sign = occluder ? SignName(e.sign) : nullptr;
  const std::string values[] = {
      e.type,
      occluder ? std::to_string(e.id) : "",
      e.camera,
      e.frame >= 0 ? std::to_string(e.frame) : "",
      IsoTimeUtc(e.wall_time),
      ShortNumberOrEmpty(e.monotonic_s),
      occluder ? ShortNumberOrEmpty(e.azimuth_deg) : "",
      occluder ? ShortNumberOrEmpty(e.elevation_deg) : "",
      occluder ? ShortNumberOrEmpty(e.extent_deg) : "",
      sign ? sign : "",
      occluder ? ShortNumberOrEmpty(e.score) : "",
      end ? ShortNumberOrEmpty(e.duration_s) : "",
      end ? ShortNumberOrEmpty(e.peak_score) : "",
      HasMessage(e) ? e.message : "",
      EventToJson(e),
  };
  static_assert(std::size(values) == std::size(kEnvironmentNames));
  std::vector<std::string> entries;
  entries.reserve(std::size(values));
  for (std::size_t i = 0; i < std::size(values); ++i) {
    std::string value = values[i];
    // The C environment cannot hold a NUL; cut there rather than pass garbage.
    value.erase(std::find(value.begin(), value.end(), '\0'), value.end());
    entries.push_back(std::string(kEnvironmentNames[i]) + "=" + value);
  }
  return entries;
}

HookRunner::HookRunner(HookOptions options) : options_(options), rate_(10) {
  const std::string errors = options_.Check();
  if (!errors.empty()) throw std::invalid_argument("hooks: " + errors);
  reaper_ = std::thread([this] { ReaperLoop(); });
}

HookRunner::~HookRunner() {
  WaitIdle(options_.timeout_s);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
    for (Child& child : children_) {
      Log()->warn("hook '{}' (pid {}) still running at shutdown; killing it", child.name, child.pid);
      SignalHook(child.pid, SIGKILL);
      child.shutdown_kill = true;
    }
  }
  wake_.notify_all();
  reaper_.join();
}

void HookRunner::Run(const std::vector<std::string>& argv, const DaemonEvent& e) {
  try {
    if (argv.empty() || argv[0].empty()) {
      std::lock_guard<std::mutex> lock(mutex_);
      ++stats_.failed_to_start;
      Log()->warn("hook for '{}' event not started: empty command", e.type);
      return;
    }
    const std::vector<std::string> own = EventEnvironment(e);
    std::vector<char*> envp;
    for (char** entry = environ; entry && *entry; ++entry)
      if (!IsOwnEnvironmentEntry(*entry)) envp.push_back(*entry);
    for (const std::string& entry : own) envp.push_back(const_cast<char*>(entry.c_str()));
    envp.push_back(nullptr);
    std::vector<char*> args;
    for (const std::string& arg : argv) args.push_back(const_cast<char*>(arg.c_str()));
    args.push_back(nullptr);

    // Held while spawning so that concurrent Run()s cannot exceed max_running.
    std::lock_guard<std::mutex> lock(mutex_);
    if (static_cast<int>(children_.size()) >= options_.max_running) {
      ++stats_.dropped;
      long suppressed = 0;
      if (rate_.ShouldLog("dropped", &suppressed))
        Log()->warn("hook '{}' for '{}' event dropped: {} hooks already running ({} dropped so far){}", argv[0],
                    e.type, children_.size(), stats_.dropped, SuppressedSuffix(suppressed));
      return;
    }

    posix_spawn_file_actions_t actions;
    posix_spawnattr_t attr;
    posix_spawn_file_actions_init(&actions);
    posix_spawnattr_init(&attr);
    posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
#if defined(__GLIBC__) && (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 34))
    // Descriptors the daemon leaked without O_CLOEXEC (camera, sockets) stay out of hooks.
    posix_spawn_file_actions_addclosefrom_np(&actions, STDERR_FILENO + 1);
#endif
    // The daemon may block signals (signalfd) or ignore SIGPIPE; a hook starts clean,
    // in its own process group so a timeout reaches everything it started.
    sigset_t empty_mask, all_signals;
    sigemptyset(&empty_mask);
    sigfillset(&all_signals);
    sigdelset(&all_signals, SIGKILL);
    sigdelset(&all_signals, SIGSTOP);
    posix_spawnattr_setsigmask(&attr, &empty_mask);
    posix_spawnattr_setsigdefault(&attr, &all_signals);
    posix_spawnattr_setpgroup(&attr, 0);
    posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP | POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
    pid_t pid = -1;
    const int rc = posix_spawnp(&pid, args[0], &actions, &attr, args.data(), envp.data());
    posix_spawn_file_actions_destroy(&actions);
    posix_spawnattr_destroy(&attr);
    if (rc != 0) {
      ++stats_.failed_to_start;
      long suppressed = 0;
      if (rate_.ShouldLog("start:" + argv[0], &suppressed))
        Log()->warn("hook '{}' for '{}' event failed to start: {}{}", argv[0], e.type, std::strerror(rc),
                    SuppressedSuffix(suppressed));
      return;
    }
    ++stats_.started;
    Child child;
    child.pid = pid;
    child.name = argv[0];
    child.deadline = std::chrono::steady_clock::now() +
                     std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                         std::chrono::duration<double>(options_.timeout_s));
    children_.push_back(std::move(child));
    Log()->debug("hook '{}' for '{}' event started (pid {})", argv[0], e.type, pid);
    wake_.notify_one();
  } catch (const std::exception& error) {
    // Allocation failure and the like: a hook is never worth the frame loop.
    std::lock_guard<std::mutex> lock(mutex_);
    ++stats_.failed_to_start;
    Log()->error("hook for '{}' event not started: {}", e.type, error.what());
  }
}

void HookRunner::ReaperLoop() {
  using Clock = std::chrono::steady_clock;
  std::unique_lock<std::mutex> lock(mutex_);
  Clock::time_point give_up{};
  bool give_up_set = false;
  while (true) {
    if (children_.empty()) {
      if (stopping_) break;
      wake_.wait(lock, [&] { return stopping_ || !children_.empty(); });
      continue;
    }
    const Clock::time_point now = Clock::now();
    if (stopping_) {
      if (!give_up_set) {
        give_up = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(kReapAfterKillS));
        give_up_set = true;
      } else if (now >= give_up) {
        Log()->error("{} hook(s) did not exit after SIGKILL; leaving them", children_.size());
        break;
      }
    }
    for (std::size_t i = 0; i < children_.size();) {
      Child& child = children_[i];
      int status = 0;
      const pid_t r = ::waitpid(child.pid, &status, WNOHANG);
      if (r == child.pid || (r < 0 && errno == ECHILD)) {
        // ECHILD: SIGCHLD is ignored in this process, the kernel reaped it; status unknown.
        if (r == child.pid && !child.term_sent && !child.shutdown_kill) {
          if (WIFEXITED(status) && WEXITSTATUS(status) != 0) {
            ++stats_.nonzero_exit;
            Log()->warn("hook '{}' (pid {}) exited with status {}", child.name, child.pid, WEXITSTATUS(status));
          } else if (WIFSIGNALED(status)) {
            ++stats_.nonzero_exit;
            Log()->warn("hook '{}' (pid {}) killed by signal {}", child.name, child.pid, WTERMSIG(status));
          } else {
            Log()->debug("hook '{}' (pid {}) finished", child.name, child.pid);
          }
        }
        children_.erase(children_.begin() + static_cast<std::ptrdiff_t>(i));
        idle_.notify_all();
        continue;
      }
      if (r == 0) {
        if (!child.term_sent && now >= child.deadline) {
          ++stats_.timed_out;
          Log()->warn("hook '{}' (pid {}) still running after {} s; sending SIGTERM", child.name, child.pid,
                      options_.timeout_s);
          SignalHook(child.pid, SIGTERM);
          child.term_sent = true;
          child.kill_at =
              now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(kKillAfterTermS));
        } else if (child.term_sent && !child.kill_sent && now >= child.kill_at) {
          Log()->warn("hook '{}' (pid {}) ignored SIGTERM; sending SIGKILL", child.name, child.pid);
          SignalHook(child.pid, SIGKILL);
          child.kill_sent = true;
        }
      }
      ++i;
    }
    if (!children_.empty()) wake_.wait_for(lock, kReapPoll);
  }
}

HookRunner::Stats HookRunner::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stats_;
}

int HookRunner::running() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int>(children_.size());
}

void HookRunner::WaitIdle(double max_seconds) {
  std::unique_lock<std::mutex> lock(mutex_);
  const auto limit = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(std::max(0.0, std::isfinite(max_seconds) ? max_seconds : 0.0)));
  idle_.wait_for(lock, limit, [&] { return children_.empty(); });
}

// ---------------------------------------------------------------------------
// Status
// ---------------------------------------------------------------------------

std::string StatusToJson(const StatusSnapshot& s) {
  JsonObject json;
  json.Str("camera", s.camera)
      .Str("state", s.state)
      .Num("fps_in", s.fps_in)
      .Num("fps_solved", s.fps_solved)
      .Int("frames_in", s.frames_in)
      .Int("frames_solved", s.frames_solved)
      .Int("frames_skipped", s.frames_skipped)
      .Int("frames_invalid", s.frames_invalid)
      .Int("frames_dropped", s.frames_dropped)
      .Int("reconnects", s.reconnects)
      .Int("events", s.events)
      .Int("open_events", s.open_events)
      .Num("solve_ms_p50", s.solve_ms_p50)
      .Num("solve_ms_p99", s.solve_ms_p99)
      .Num("frame_ms_p50", s.frame_ms_p50)
      .Num("frame_ms_p99", s.frame_ms_p99)
      .Num("noise_sigma", s.noise_sigma)
      .Num("condition_estimate", s.condition_estimate)
      .Num("filter_latency_s", s.filter_latency_s);
  // last_event is a line EventToJson made: embed it as an object, not a string to decode twice.
  const bool object = s.last_event.size() >= 2 && s.last_event.front() == '{' && s.last_event.back() == '}' &&
                      s.last_event.find('\n') == std::string::npos;
  if (object) {
    json.Raw("last_event", s.last_event);
  } else {
    json.Null("last_event");
  }
  const std::string updated = IsoTimeUtc(s.updated_wall_time);
  if (updated.empty()) {
    json.Null("updated");
  } else {
    json.Str("updated", updated);
  }
  json.Num("updated_wall_time", s.updated_wall_time);
  return json.Done();
}

void WriteStatusJson(const std::string& path, const StatusSnapshot& s) {
  // One limiter per process for this function: status writes are periodic and
  // a full disk would otherwise log on every one.
  static RateLimitedLog rate(60);
  try {
    const std::string text = StatusToJson(s) + "\n";
    const fs::path parent = fs::path(path).parent_path();
    if (!parent.empty()) {
      std::error_code ignored;  // the write below reports the real problem
      fs::create_directories(parent, ignored);
    }
    WriteFileAtomically(path, text.data(), text.size());
  } catch (const std::exception& error) {
    long suppressed = 0;
    if (rate.ShouldLog(path, &suppressed))
      Log()->error("status file: {}{}", error.what(), SuppressedSuffix(suppressed));
  }
}

// ---------------------------------------------------------------------------
// LatencyWindow
// ---------------------------------------------------------------------------

LatencyWindow::LatencyWindow(int n) {
  if (n < 1) throw std::invalid_argument("LatencyWindow: n must be >= 1, got " + std::to_string(n));
  capacity_ = static_cast<std::size_t>(n);
  samples_.reserve(capacity_);
}

void LatencyWindow::Add(double v) {
  if (!std::isfinite(v)) return;
  ++total_;
  if (samples_.size() < capacity_) {
    samples_.push_back(v);
    return;
  }
  samples_[next_] = v;
  next_ = (next_ + 1) % capacity_;
}

double LatencyWindow::Percentile(double p) const {
  if (samples_.empty()) return std::numeric_limits<double>::quiet_NaN();
  if (std::isnan(p)) return std::numeric_limits<double>::quiet_NaN();
  p = std::clamp(p, 0.0, 100.0);
  std::vector<double> sorted = samples_;
  std::sort(sorted.begin(), sorted.end());
  const double rank = p / 100.0 * static_cast<double>(sorted.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(rank));
  const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
  const double t = rank - static_cast<double>(lo);
  return sorted[lo] + t * (sorted[hi] - sorted[lo]);
}

long LatencyWindow::count() const { return static_cast<long>(samples_.size()); }

long LatencyWindow::total() const { return total_; }

}  // namespace umbra

namespace umbra {
namespace {
std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }
}  // namespace
}  // namespace umbra
