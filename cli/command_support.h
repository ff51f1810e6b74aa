// Helpers shared by the `umbra` command families (model_commands.cc,
// render_commands.cc, replay_commands.cc, commands.cc); not part of the CLI's
// interface. Thread-safe.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include <spdlog/spdlog.h>

namespace umbra::cli_internal {

// The "cli" logger (set up by SetupLogging, daemon/logging.h; null before).
inline std::shared_ptr<spdlog::logger> Log() { return spdlog::get("cli"); }

// FRAME.exr -> FRAME.png: where a map's preview goes.
inline std::string PreviewPathFor(const std::string& exr) {
  std::filesystem::path p(exr);
  p.replace_extension(".png");
  return p.string();
}

}  // namespace umbra::cli_internal
