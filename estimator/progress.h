// Progress of long work: an atomic counter the workers bump and a reporter
// callback the caller chooses (a terminal bar, a log line, systemd STATUS=).
// The callback is invoked from worker threads, serialised, and backs off so
// that it runs at most every `min_interval_s` seconds (and once at the end).
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>

namespace umbra {

// done, total, seconds elapsed.
using ProgressCallback = std::function<void(std::uint64_t, std::uint64_t, double)>;

class Progress {
 public:
  Progress(std::uint64_t total, ProgressCallback callback, double min_interval_s = 0.25);
  void Add(std::uint64_t n);
  // Reports the final state once.
  void Finish();
  double Elapsed() const;

 private:
  std::uint64_t total_;
  std::atomic<std::uint64_t> done_{0};
  ProgressCallback callback_;
  double min_interval_s_;
  std::chrono::steady_clock::time_point start_;
  std::mutex mutex_;
  double last_report_s_ = -1e9;
};

}  // namespace umbra
