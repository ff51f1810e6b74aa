// Helpers shared by the files behind daemon/outputs.h (event_json.cc,
// event_log.cc, map_store.cc, hooks.cc, status.cc); not part of the
// daemon's interface. Thread-compatible (Log() is thread-safe).
#pragma once

#include <memory>
#include <string>

#include "daemon/outputs.h"

namespace umbra::outputs_internal {

// The "umbrad" logger (daemon/logging.h: DaemonLogger).
std::shared_ptr<spdlog::logger> Log();

// " (N similar suppressed)" after a rate-limited line, "" for none.
std::string SuppressedSuffix(long suppressed);

// Which optional fields an event type carries (daemon/outputs.h schema).
bool HasEndFields(const std::string& type);
bool HasMessage(const DaemonEvent& e);
// "blocked" (< 0), "revealed" (> 0), nullptr (0: undetermined).
const char* SignName(int sign);

// JsonNumber for a finite value, "" otherwise (hook environment values).
std::string ShortNumberOrEmpty(double v);

// Builds one JSON object, keys in insertion order.
class JsonObject {
 public:
  JsonObject& Str(const char* key, const std::string& value) { return Raw(key, JsonString(value)); }
  JsonObject& Num(const char* key, double value) { return Raw(key, JsonNumber(value)); }
  JsonObject& Int(const char* key, long long value) { return Raw(key, std::to_string(value)); }
  JsonObject& Null(const char* key) { return Raw(key, "null"); }
  // An ISO 8601 time (IsoTimeUtc), or null when there is none ("").
  JsonObject& TimeOrNull(const char* key, const std::string& iso_time) {
    return iso_time.empty() ? Null(key) : Str(key, iso_time);
  }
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

}  // namespace umbra::outputs_internal
