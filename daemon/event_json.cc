// The event log's JSON: numbers, strings (UTF-8 repaired), ISO 8601 times, events.
#include "daemon/outputs.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <chrono>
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

namespace umbra {

using outputs_internal::HasEndFields;
using outputs_internal::HasMessage;
using outputs_internal::JsonObject;
using outputs_internal::Log;
using outputs_internal::ShortNumberOrEmpty;
using outputs_internal::SignName;
using outputs_internal::SuppressedSuffix;
namespace fs = std::filesystem;

namespace {

// Length of the well-formed UTF-8 sequence at s[i] (RFC 3629: no overlongs,
// no surrogates, <= U+10FFFF), or 0 if it is not one.
std::size_t Utf8SequenceLength(const std::string& s, std::size_t i) {
  const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char c = byte(i);
  std::size_t n;
  unsigned char lo = 0x80, hi = 0xBF;  // allowed range of the second byte
  if (c < 0x80) return 1;
  if (c >= 0xC2 && c <= 0xDF) {
    n = 2;
  } else if (c >= 0xE0 && c <= 0xEF) {
    n = 3;
    if (c == 0xE0) lo = 0xA0;
    if (c == 0xED) hi = 0x9F;
  } else if (c >= 0xF0 && c <= 0xF4) {
    n = 4;
    if (c == 0xF0) lo = 0x90;
    if (c == 0xF4) hi = 0x8F;
  } else {
    return 0;
  }
  if (i + n > s.size()) return 0;
  if (byte(i + 1) < lo || byte(i + 1) > hi) return 0;
  for (std::size_t k = 2; k < n; ++k)
    if (byte(i + k) < 0x80 || byte(i + k) > 0xBF) return 0;
  return n;
}

// Howard Hinnant's civil_from_days: days since 1970-01-01 -> (y, m, d),
// proleptic Gregorian; exact for the whole range used here, unlike gmtime_r
// whose time_t range and error handling vary.
void CivilFromDays(long long z, long long* y, unsigned* m, unsigned* d) {
  z += 719468;
  const long long era = (z >= 0 ? z : z - 146096) / 146097;
  const unsigned doe = static_cast<unsigned>(z - era * 146097);
  const unsigned yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
  const unsigned doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
  const unsigned mp = (5 * doy + 2) / 153;
  *d = doy - (153 * mp + 2) / 5 + 1;
  *m = mp < 10 ? mp + 3 : mp - 9;
  *y = static_cast<long long>(yoe) + era * 400 + (*m <= 2 ? 1 : 0);
}

long long FloorDiv(long long a, long long b) { return a / b - ((a % b != 0) && ((a < 0) != (b < 0)) ? 1 : 0); }

}  // namespace

// ---------------------------------------------------------------------------
// JSON
// ---------------------------------------------------------------------------

bool IsOccluderEvent(const std::string& type) { return type == "start" || type == "update" || type == "end"; }

std::string JsonNumber(double v) {
  if (!std::isfinite(v)) return "null";
  char buffer[64];
  const std::to_chars_result r = std::to_chars(buffer, buffer + sizeof(buffer), v);
  return std::string(buffer, r.ptr);
}

std::string JsonString(const std::string& s) {
  std::string out;
  out.reserve(s.size() + 2);
  out += '"';
  for (std::size_t i = 0; i < s.size();) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c == '"' || c == '\\') {
      out += '\\';
      out += static_cast<char>(c);
      ++i;
    } else if (c < 0x20) {
      switch (c) {
        case '\n': out += "\\n"; break;
        case '\r': out += "\\r"; break;
        case '\t': out += "\\t"; break;
        case '\b': out += "\\b"; break;
        case '\f': out += "\\f"; break;
        default: {
          char escaped[8];
          std::snprintf(escaped, sizeof(escaped), "\\u%04x", c);
          out += escaped;
        }
      }
      ++i;
    } else if (c < 0x80) {
      out += static_cast<char>(c);
      ++i;
    } else {
      const std::size_t n = Utf8SequenceLength(s, i);
      if (n == 0) {
        out += "\\ufffd";
        ++i;
      } else {
        out.append(s, i, n);
        i += n;
      }
    }
  }
  out += '"';
  return out;
}

std::string IsoTimeUtc(double unix_seconds) {
  // Years 0000..9999 only: ISO 8601 basic four-digit years.
  constexpr double kMin = -62167219200.0;  // 0000-01-01T00:00:00Z
  constexpr double kMax = 253402300800.0;  // 10000-01-01T00:00:00Z
  if (!std::isfinite(unix_seconds) || unix_seconds < kMin || unix_seconds >= kMax) return "";
  const long long total_ms = std::llround(unix_seconds * 1000.0);
  if (total_ms >= static_cast<long long>(kMax) * 1000) return "";  // rounded up past 9999-12-31T23:59:59.999
  const long long seconds = FloorDiv(total_ms, 1000);
  const int ms = static_cast<int>(total_ms - seconds * 1000);
  const long long days = FloorDiv(seconds, 86400);
  const int second_of_day = static_cast<int>(seconds - days * 86400);
  long long year;
  unsigned month, day;
  CivilFromDays(days, &year, &month, &day);
  char buffer[64];  // ample: GCC cannot see the ranges are bounded
  std::snprintf(buffer, sizeof(buffer), "%04lld-%02u-%02uT%02d:%02d:%02d.%03dZ", year, month, day,
                second_of_day / 3600, second_of_day / 60 % 60, second_of_day % 60, ms);
  return buffer;
}

double NowUnix() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string EventToJson(const DaemonEvent& e) {
  JsonObject json;
  json.Str("type", e.type);
  const bool occluder = IsOccluderEvent(e.type);
  if (occluder) json.Int("id", e.id);
  json.Str("camera", e.camera);
  if (!e.run.empty()) json.Str("run", e.run);
  if (e.frame >= 0) {
    json.Int("frame", e.frame);
  } else {
    json.Null("frame");
  }
  json.TimeOrNull("time", IsoTimeUtc(e.wall_time));
  json.Num("monotonic_s", e.monotonic_s);
  if (occluder) {
    json.Num("azimuth_deg", e.azimuth_deg).Num("elevation_deg", e.elevation_deg).Num("extent_deg", e.extent_deg);
    const char* sign = SignName(e.sign);
    if (sign) {
      json.Str("sign", sign);
    } else {
      json.Null("sign");
    }
    json.Num("score", e.score);
    if (e.near || !(e.scale_deg > 0)) {
      json.Null("scale_deg");
    } else {
      json.Num("scale_deg", e.scale_deg);
    }
    json.Str("kind", e.near ? "near" : "distant");
    if (e.near) {
      json.Num("distance_m", e.distance_m)
          .Raw("position_m", "[" + JsonNumber(e.position_x_m) + "," + JsonNumber(e.position_y_m) + "]");
    } else {
      json.Null("distance_m").Null("position_m");
    }
  }
  if (HasEndFields(e.type)) {
    json.Num("duration_s", e.duration_s)
        .Num("peak_score", e.peak_score)
        .Num("peak_azimuth_deg", e.peak_azimuth_deg)
        .Num("peak_elevation_deg", e.peak_elevation_deg);
  }
  if (e.type == "unexplained_change") {
    json.Num("score", e.score)
        .Num("residual_ratio", e.residual_ratio)
        .Num("explained_fraction", e.explained_fraction);
    if (e.has_region) {
      json.Raw("region_px", "[" + JsonNumber(e.region_u_min) + "," + JsonNumber(e.region_v_min) + "," +
                                JsonNumber(e.region_u_max) + "," + JsonNumber(e.region_v_max) + "]");
      json.Raw("region_centroid_px", "[" + JsonNumber(e.region_u) + "," + JsonNumber(e.region_v) + "]");
    } else {
      json.Null("region_px");
    }
  }
  if (HasEndFields(e.type) && !e.reason.empty()) json.Str("reason", e.reason);
  if (HasMessage(e)) json.Str("message", e.message);
  return json.Done();
}

}  // namespace umbra
