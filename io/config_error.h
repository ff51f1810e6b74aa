// The one error type of every file umbra reads (scenes, recordings, the
// daemon's configuration, sequence specs, report specs): the message names
// the file, the line and the dotted key, "FILE:LINE: KEY: detail", so a user
// can go straight to the mistake. Thrown by the loaders; caught in main, a
// CLI command or the daemon's reload path.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace umbra {

class ConfigError : public std::runtime_error {
 public:
  struct Problem {
    int line = 0;     // 1-based; 0 = not known
    std::string key;  // dotted key path; empty = the file as a whole
    std::string detail;
  };
  // what() = "FILE:LINE: KEY: detail" (":LINE" left out when line is 0, "KEY: " when key is empty).
  ConfigError(const std::string& file, int line, const std::string& key, const std::string& detail);
  // Several problems at once: what() has one such line per problem, joined by
  // newlines; file(), line(), key() and detail() describe the first.
  ConfigError(const std::string& file, const std::vector<Problem>& problems);

  const std::string& file() const { return file_; }
  int line() const { return line_; }
  const std::string& key() const { return key_; }
  const std::string& detail() const { return detail_; }

  static std::string Format(const std::string& file, int line, const std::string& key,
                            const std::string& detail);

 private:
  std::string file_;
  int line_ = 0;
  std::string key_;
  std::string detail_;
};

}  // namespace umbra
