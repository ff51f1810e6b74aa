// Event hooks: spawned without a shell, reaped and timed out by a background thread.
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
#include "daemon/outputs_internal.h"

extern char** environ;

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
  if (max_queued < 0) errors += "hook max_queued must be >= 0, got " + std::to_string(max_queued) + "\n";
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
    if (!queue_.empty()) {
      stats_.dropped += static_cast<long>(queue_.size());
      Log()->error("{} queued hook(s) never started: the daemon is stopping ({} dropped in all)", queue_.size(),
                   stats_.dropped);
      queue_.clear();
    }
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
    Pending pending;
    pending.argv = argv;
    pending.environment = EventEnvironment(e);
    pending.event_type = e.type;
    // Held while spawning so that concurrent Run()s cannot exceed max_running.
    std::lock_guard<std::mutex> lock(mutex_);
    if (static_cast<int>(children_.size()) < options_.max_running && queue_.empty()) {
      SpawnLocked(pending);
      return;
    }
    if (static_cast<int>(queue_.size()) >= options_.max_queued) {
      ++stats_.dropped;
      long suppressed = 0;
      if (rate_.ShouldLog("dropped", &suppressed))
        Log()->error("hook '{}' for '{}' event dropped: {} hooks running and {} queued, the queue's limit ({} "
                     "dropped so far){}",
                     argv[0], e.type, children_.size(), queue_.size(), stats_.dropped, SuppressedSuffix(suppressed));
      return;
    }
    queue_.push_back(std::move(pending));
    ++stats_.queued;
    long suppressed = 0;
    if (rate_.ShouldLog("queued", &suppressed))
      Log()->info("hook '{}' for '{}' event queued: {} hooks already running ({} queued){}", argv[0], e.type,
                  children_.size(), queue_.size(), SuppressedSuffix(suppressed));
  } catch (const std::exception& error) {
    // Allocation failure and the like: a hook is never worth the frame loop.
    std::lock_guard<std::mutex> lock(mutex_);
    ++stats_.failed_to_start;
    Log()->error("hook for '{}' event not started: {}", e.type, error.what());
  }
}

void HookRunner::StartQueuedLocked() {
  while (!queue_.empty() && static_cast<int>(children_.size()) < options_.max_running && !stopping_) {
    Pending next = std::move(queue_.front());
    queue_.pop_front();
    SpawnLocked(next);
  }
}

void HookRunner::SpawnLocked(const Pending& p) {
  // The daemon's environment as it is now (at spawn, not at Run), minus our own names.
  std::vector<char*> envp;
  for (char** entry = environ; entry && *entry; ++entry)
    if (!IsOwnEnvironmentEntry(*entry)) envp.push_back(*entry);
  for (const std::string& entry : p.environment) envp.push_back(const_cast<char*>(entry.c_str()));
  envp.push_back(nullptr);
  std::vector<char*> args;
  for (const std::string& arg : p.argv) args.push_back(const_cast<char*>(arg.c_str()));
  args.push_back(nullptr);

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
    if (rate_.ShouldLog("start:" + p.argv[0], &suppressed))
      Log()->warn("hook '{}' for '{}' event failed to start: {}{}", p.argv[0], p.event_type, std::strerror(rc),
                  SuppressedSuffix(suppressed));
    return;
  }
  ++stats_.started;
  Child child;
  child.pid = pid;
  child.name = p.argv[0];
  child.deadline = std::chrono::steady_clock::now() +
                   std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                       std::chrono::duration<double>(options_.timeout_s));
  children_.push_back(std::move(child));
  Log()->debug("hook '{}' for '{}' event started (pid {})", p.argv[0], p.event_type, pid);
  wake_.notify_one();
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
        // A slot is free: the oldest queued hook takes it (appended, so this loop reaps it too).
        StartQueuedLocked();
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

int HookRunner::queued() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int>(queue_.size());
}

int HookRunner::running() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int>(children_.size());
}

void HookRunner::WaitIdle(double max_seconds) {
  std::unique_lock<std::mutex> lock(mutex_);
  const auto limit = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(std::max(0.0, std::isfinite(max_seconds) ? max_seconds : 0.0)));
  idle_.wait_for(lock, limit, [&] { return children_.empty() && queue_.empty(); });
}

}  // namespace umbra
