#include "io/config_error.h"

namespace umbra {

std::string ConfigError::Format(const std::string& file, int line, const std::string& key,
                                const std::string& detail) {
  std::string text = file;
  if (line > 0) text += ":" + std::to_string(line);
  text += ": ";
  if (!key.empty()) text += key + ": ";
  return text + detail;
}

namespace {

std::string FormatAll(const std::string& file, const std::vector<ConfigError::Problem>& problems) {
  std::string text;
  for (const ConfigError::Problem& p : problems) {
    if (!text.empty()) text += "\n";
    text += ConfigError::Format(file, p.line, p.key, p.detail);
  }
  return problems.empty() ? ConfigError::Format(file, 0, "", "invalid scene") : text;
}

}  // namespace

ConfigError::ConfigError(const std::string& file, int line, const std::string& key, const std::string& detail)
    : std::runtime_error(Format(file, line, key, detail)),
      file_(file),
      line_(line),
      key_(key),
      detail_(detail) {}

ConfigError::ConfigError(const std::string& file, const std::vector<Problem>& problems)
    : std::runtime_error(FormatAll(file, problems)), file_(file) {
  if (!problems.empty()) {
    line_ = problems[0].line;
    key_ = problems[0].key;
    detail_ = problems[0].detail;
  }
}

}  // namespace umbra
