// What the tests of umbrad's outputs (event_json_test.cc, event_log_test.cc,
// map_store_test.cc, hooks_test.cc, status_test.cc) share: a strict JSON
// reader, file helpers and typical events.
#pragma once

#include "daemon/outputs.h"

#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/support/test_support.h"

namespace umbra::outputs_test {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// ---------------------------------------------------------------------------
// A strict JSON (RFC 8259) reader: rejects NaN, Infinity, trailing commas,
// unescaped control characters and trailing text, which a YAML parser or a
// lenient JSON library would let through.
// ---------------------------------------------------------------------------
struct Json {
  enum Kind { kNull, kBool, kNumber, kString, kObject, kArray } kind = kNull;
  bool boolean = false;
  double number = 0;
  std::string text;
  std::map<std::string, Json> members;
  std::vector<std::string> keys;  // in file order
  std::vector<Json> items;

  bool Has(const std::string& key) const { return members.count(key) > 0; }
  const Json& operator[](const std::string& key) const {
    static const Json missing;
    auto it = members.find(key);
    return it == members.end() ? missing : it->second;
  }
};

class JsonReader {
 public:
  explicit JsonReader(const std::string& s) : s_(s) {}
  std::optional<Json> Document() {
    Json value;
    Space();
    if (!Value(&value)) return std::nullopt;
    Space();
    if (i_ != s_.size()) return std::nullopt;
    return value;
  }

 private:
  void Space() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r')) ++i_;
  }
  bool Literal(const char* word) {
    const std::size_t n = std::strlen(word);
    if (s_.compare(i_, n, word) != 0) return false;
    i_ += n;
    return true;
  }
  bool Value(Json* out) {
    if (i_ >= s_.size()) return false;
    const char c = s_[i_];
    if (c == '{') return Object(out);
    if (c == '[') return Array(out);
    if (c == '"') {
      out->kind = Json::kString;
      return String(&out->text);
    }
    if (c == 't' && Literal("true")) {
      out->kind = Json::kBool;
      out->boolean = true;
      return true;
    }
    if (c == 'f' && Literal("false")) {
      out->kind = Json::kBool;
      return true;
    }
    if (c == 'n' && Literal("null")) {
      out->kind = Json::kNull;
      return true;
    }
    return Number(out);
  }
  bool Number(Json* out) {
    static const std::regex kNumber(R"(-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?)");
    std::size_t end = i_;
    while (end < s_.size() && std::strchr("+-0123456789.eE", s_[end])) ++end;
    const std::string token = s_.substr(i_, end - i_);
    if (token.empty() || !std::regex_match(token, kNumber)) return false;
    out->kind = Json::kNumber;
    out->number = std::stod(token);
    i_ = end;
    return true;
  }
  static void AppendUtf8(unsigned cp, std::string* out) {
    if (cp < 0x80) {
      *out += static_cast<char>(cp);
    } else if (cp < 0x800) {
      *out += static_cast<char>(0xC0 | (cp >> 6));
      *out += static_cast<char>(0x80 | (cp & 0x3F));
    } else if (cp < 0x10000) {
      *out += static_cast<char>(0xE0 | (cp >> 12));
      *out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      *out += static_cast<char>(0x80 | (cp & 0x3F));
    } else {
      *out += static_cast<char>(0xF0 | (cp >> 18));
      *out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
      *out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      *out += static_cast<char>(0x80 | (cp & 0x3F));
    }
  }
  bool Hex4(unsigned* cp) {
    if (i_ + 4 > s_.size()) return false;
    *cp = 0;
    for (int k = 0; k < 4; ++k) {
      const char h = s_[i_++];
      *cp <<= 4;
      if (h >= '0' && h <= '9') *cp |= h - '0';
      else if (h >= 'a' && h <= 'f') *cp |= h - 'a' + 10;
      else if (h >= 'A' && h <= 'F') *cp |= h - 'A' + 10;
      else return false;
    }
    return true;
  }
  bool String(std::string* out) {
    ++i_;  // opening quote
    while (i_ < s_.size()) {
      const unsigned char c = static_cast<unsigned char>(s_[i_]);
      if (c == '"') {
        ++i_;
        return true;
      }
      if (c < 0x20) return false;
      if (c != '\\') {
        *out += static_cast<char>(c);
        ++i_;
        continue;
      }
      if (++i_ >= s_.size()) return false;
      const char e = s_[i_++];
      switch (e) {
        case '"': *out += '"'; break;
        case '\\': *out += '\\'; break;
        case '/': *out += '/'; break;
        case 'b': *out += '\b'; break;
        case 'f': *out += '\f'; break;
        case 'n': *out += '\n'; break;
        case 'r': *out += '\r'; break;
        case 't': *out += '\t'; break;
        case 'u': {
          unsigned cp;
          if (!Hex4(&cp)) return false;
          if (cp >= 0xD800 && cp <= 0xDBFF) {
            unsigned low;
            if (!Literal("\\u") || !Hex4(&low) || low < 0xDC00 || low > 0xDFFF) return false;
            cp = 0x10000 + ((cp - 0xD800) << 10) + (low - 0xDC00);
          }
          AppendUtf8(cp, out);
          break;
        }
        default: return false;
      }
    }
    return false;
  }
  bool Object(Json* out) {
    out->kind = Json::kObject;
    ++i_;
    Space();
    if (i_ < s_.size() && s_[i_] == '}') {
      ++i_;
      return true;
    }
    while (true) {
      Space();
      std::string key;
      if (i_ >= s_.size() || s_[i_] != '"' || !String(&key)) return false;
      Space();
      if (i_ >= s_.size() || s_[i_++] != ':') return false;
      Space();
      Json value;
      if (!Value(&value)) return false;
      if (out->members.count(key)) return false;  // duplicate keys: not what we write
      out->keys.push_back(key);
      out->members[key] = std::move(value);
      Space();
      if (i_ >= s_.size()) return false;
      if (s_[i_] == ',') {
        ++i_;
        continue;
      }
      if (s_[i_] == '}') {
        ++i_;
        return true;
      }
      return false;
    }
  }
  bool Array(Json* out) {
    out->kind = Json::kArray;
    ++i_;
    Space();
    if (i_ < s_.size() && s_[i_] == ']') {
      ++i_;
      return true;
    }
    while (true) {
      Space();
      Json value;
      if (!Value(&value)) return false;
      out->items.push_back(std::move(value));
      Space();
      if (i_ >= s_.size()) return false;
      if (s_[i_] == ',') {
        ++i_;
        continue;
      }
      if (s_[i_] == ']') {
        ++i_;
        return true;
      }
      return false;
    }
  }
  const std::string& s_;
  std::size_t i_ = 0;
};

inline Json ParseOrFail(const std::string& line) {
  std::optional<Json> json = JsonReader(line).Document();
  EXPECT_TRUE(json.has_value()) << "not strict JSON: " << line;
  return json.value_or(Json{});
}

inline std::vector<std::string> ReadLines(const fs::path& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

inline void WriteBytes(const fs::path& path, std::size_t n) {
  std::ofstream out(path, std::ios::binary);
  out << std::string(n, 'x');
}

inline double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

inline constexpr double kJune1Noon = 1780315200.0;  // 2026-06-01T12:00:00Z

inline DaemonEvent Occluder(const std::string& type, long id) {
  DaemonEvent e;
  e.type = type;
  e.id = id;
  e.camera = "porch";
  e.frame = 1234;
  e.wall_time = kJune1Noon + 0.1;
  e.monotonic_s = 5021.25;
  e.azimuth_deg = 12.5;
  e.elevation_deg = 30.25;
  e.extent_deg = 8;
  e.sign = -1;
  e.score = 7.5;
  e.scale_deg = 5;
  e.duration_s = 3.5;
  e.peak_score = 9.75;
  e.peak_azimuth_deg = 14;
  e.peak_elevation_deg = 31;
  return e;
}

inline DaemonEvent CameraEvent(const std::string& type, const std::string& message) {
  DaemonEvent e;
  e.type = type;
  e.camera = "porch";
  e.wall_time = kJune1Noon;
  e.monotonic_s = 10;
  e.message = message;
  e.azimuth_deg = 99;  // must not leak into a non-occluder line
  e.id = 5;
  return e;
}

}  // namespace umbra::outputs_test
