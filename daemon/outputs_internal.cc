#include "daemon/outputs_internal.h"

#include <cmath>

#include "daemon/logging.h"

namespace umbra::outputs_internal {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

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

std::string ShortNumberOrEmpty(double v) { return std::isfinite(v) ? JsonNumber(v) : std::string(); }

}  // namespace umbra::outputs_internal
