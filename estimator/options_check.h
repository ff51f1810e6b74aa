// Internal to estimator/ .cc files: turning an options struct's Check()
// list into the exception its consumer throws (a setup failure).
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace umbra::internal {

// Throws std::invalid_argument("WHAT: e1; e2") if errors is not empty.
inline void ThrowIfBad(const std::string& what, const std::vector<std::string>& errors) {
  if (errors.empty()) return;
  std::string message = what + ":";
  for (const std::string& e : errors) message += " " + e + ";";
  message.pop_back();
  throw std::invalid_argument(message);
}

}  // namespace umbra::internal
