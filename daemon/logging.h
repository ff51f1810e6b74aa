// The executables' logging: one sink for every named logger (journald under
// systemd, coloured stderr otherwise). Only `umbra` and `umbrad` call
// SetupLogging; libraries use their named loggers and never choose sinks.
#pragma once

#include <memory>
#include <string>

#include <spdlog/logger.h>

namespace umbra {

// Creates the named loggers (cli, transport, solver, io, estimator, umbrad,
// v4l2) on one sink: the journal (with priorities, syslog identifier
// `ident`) when JOURNAL_STREAM is set (a systemd service), coloured stderr
// otherwise. Level from `level` ("" = SPDLOG_LEVEL or info).
void SetupLogging(const std::string& level, const std::string& ident = "umbra");

// The daemon's logger ("umbrad"), created on stderr if SetupLogging has not run (tests).
std::shared_ptr<spdlog::logger> DaemonLogger();

}  // namespace umbra
