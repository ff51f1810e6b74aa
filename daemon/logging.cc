#include "daemon/logging.h"

#include <cstdlib>

#include <spdlog/cfg/env.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/sinks/systemd_sink.h>
#include <spdlog/spdlog.h>

namespace umbra {

void SetupLogging(const std::string& level, const std::string& ident) {
  std::shared_ptr<spdlog::sinks::sink> sink;
  if (std::getenv("JOURNAL_STREAM")) {
    // Under systemd: straight to the journal, with each line's priority and
    // the logger's name as the syslog identifier's suffix.
    sink = std::make_shared<spdlog::sinks::systemd_sink_mt>(ident, /*enable_formatting=*/true);
    sink->set_pattern("%n: %v");
  } else {
    sink = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
    sink->set_pattern("%^[%H:%M:%S.%e] %n %l:%$ %v");
  }
  for (const char* name : {"cli", "transport", "solver", "io", "estimator", "umbrad", "v4l2"}) {
    if (spdlog::get(name)) spdlog::drop(name);
    auto logger = std::make_shared<spdlog::logger>(name, sink);
    spdlog::register_logger(logger);
  }
  spdlog::set_default_logger(spdlog::get("cli"));
  spdlog::set_level(spdlog::level::info);
  spdlog::cfg::load_env_levels();
  if (!level.empty()) spdlog::set_level(spdlog::level::from_str(level));
}

std::shared_ptr<spdlog::logger> DaemonLogger() {
  if (std::shared_ptr<spdlog::logger> logger = spdlog::get("umbrad")) return logger;
  try {
    return spdlog::stderr_color_mt("umbrad");
  } catch (const spdlog::spdlog_ex&) {
    // Another thread registered it between get() and here.
    return spdlog::get("umbrad");
  }
}

}  // namespace umbra
