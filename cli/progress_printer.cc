#include "cli/progress_printer.h"

#include <unistd.h>

#include <cstdio>
#include <memory>

#include <spdlog/spdlog.h>

namespace umbra {

ProgressCallback MakeProgressPrinter(const std::string& label, const std::string& unit, bool quiet) {
  if (quiet) return {};
  const bool tty = isatty(fileno(stderr));
  auto last_decile = std::make_shared<int>(-1);
  return [label, unit, tty, last_decile](std::uint64_t done, std::uint64_t total, double seconds) {
    const double fraction = total > 0 ? static_cast<double>(done) / total : 1.0;
    const double eta = fraction > 0 ? seconds * (1 - fraction) / fraction : 0;
    if (tty) {
      constexpr int kWidth = 30;
      const int filled = static_cast<int>(fraction * kWidth);
      std::string bar(filled, '=');
      if (filled < kWidth) bar += '>' + std::string(kWidth - filled - 1, ' ');
      std::fprintf(stderr, "\r%s [%s] %3.0f%% %llu/%llu %s %.1f s, ETA %.0f s ", label.c_str(), bar.c_str(),
                   100 * fraction, static_cast<unsigned long long>(done), static_cast<unsigned long long>(total),
                   unit.c_str(), seconds, eta);
      if (done >= total) std::fprintf(stderr, "\n");
      std::fflush(stderr);
      return;
    }
    const int decile = static_cast<int>(fraction * 10);
    if (decile != *last_decile) {
      *last_decile = decile;
      spdlog::get("cli")->info("{}: {:.0f}% ({}/{} {}), {:.1f} s, ETA {:.0f} s", label, 100 * fraction, done, total,
                               unit, seconds, eta);
    }
  };
}

}  // namespace umbra
