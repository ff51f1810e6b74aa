#include "estimator/progress.h"

namespace umbra {

Progress::Progress(std::uint64_t total, ProgressCallback callback, double min_interval_s)
    : total_(total), callback_(std::move(callback)), min_interval_s_(min_interval_s),
      start_(std::chrono::steady_clock::now()) {}

double Progress::Elapsed() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::Add(std::uint64_t n) {
  const std::uint64_t done = done_.fetch_add(n) + n;
  if (!callback_) return;
  const double now = Elapsed();
  if (now - last_report_s_ < min_interval_s_) return;  // racy read is fine: only a hint
  std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
  if (!lock.owns_lock() || now - last_report_s_ < min_interval_s_) return;
  last_report_s_ = now;
  callback_(done, total_, now);
}

void Progress::Finish() {
  if (!callback_) return;
  std::lock_guard<std::mutex> lock(mutex_);
  callback_(done_.load(), total_, Elapsed());
}

}  // namespace umbra
