#include "io/strict_yaml.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string_view>

#include <spdlog/fmt/fmt.h>

#include "estimator/limits.h"
#include "io/bounded_read.h"

namespace umbra {

namespace {

int LineOf(const YAML::Node& node, int fallback) {
  const YAML::Mark mark = node.Mark();
  return mark.line >= 0 ? mark.line + 1 : fallback;
}

// A quoted scalar ("1.5") is a string, never a number or a boolean.
bool IsPlainScalar(const YAML::Node& node) { return node.IsScalar() && node.Tag() != "!"; }

// The scalar without a leading '+', which std::from_chars does not take.
std::string_view Unsigned(const YAML::Node& node) {
  std::string_view s = node.Scalar();
  if (!s.empty() && s[0] == '+') s.remove_prefix(1);
  return s;
}

}  // namespace

std::string JoinKeys(const std::vector<std::string>& keys) {
  std::string text;
  for (const std::string& key : keys) text += (text.empty() ? "" : ", ") + key;
  return text;
}

std::string DescribeYaml(const YAML::Node& node) {
  if (!node.IsDefined() || node.IsNull()) return "nothing";
  if (node.IsMap()) return "a map";
  if (node.IsSequence()) return "a list";
  std::string s = node.Scalar();
  if (s.size() > 40) s = s.substr(0, 40) + "...";
  return node.Tag() == "!" ? "the string \"" + s + "\"" : "'" + s + "'";
}

YamlValue YamlValue::Root(const std::string& file, const YAML::Node& root) {
  return YamlValue{file, root, "", LineOf(root, 1), 1};
}

void YamlValue::Fail(const std::string& detail) const { throw ConfigError(file, line, key, detail); }

void YamlValue::FailAtKey(const std::string& detail) const { throw ConfigError(file, key_line, key, detail); }

double YamlValue::Number() const {
  if (!IsPlainScalar(node)) Fail("expected a number, got " + DescribeYaml(node));
  const std::string_view s = Unsigned(node);
  double value = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
  if (s.empty() || ec != std::errc() || end != s.data() + s.size())
    Fail("expected a number, got " + DescribeYaml(node));
  if (!std::isfinite(value)) Fail("expected a finite number, got " + DescribeYaml(node));
  return value;
}

long long YamlValue::Integer(long long lo, long long hi) const {
  if (!IsPlainScalar(node)) Fail("expected an integer, got " + DescribeYaml(node));
  const std::string_view s = Unsigned(node);
  long long value = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
  if (s.empty() || ec != std::errc() || end != s.data() + s.size())
    Fail("expected an integer, got " + DescribeYaml(node));
  if (value < lo || value > hi)
    Fail("must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + std::to_string(value));
  return value;
}

bool YamlValue::Boolean() const {
  bool value = false;
  if (!IsPlainScalar(node) || !YAML::convert<bool>::decode(node, value))
    Fail("expected true or false, got " + DescribeYaml(node));
  return value;
}

std::string YamlValue::String() const {
  if (!node.IsScalar() || node.Scalar().empty()) Fail("expected a string, got " + DescribeYaml(node));
  // No control characters but tab and newline: a lone carriage return stays in a plain scalar (at the end of
  // a file, say), names a path no one meant, and did not survive DescribeConfig's round trip (config fuzz target).
  for (const char c : node.Scalar())
    if ((static_cast<unsigned char>(c) < 0x20 && c != '\t' && c != '\n') || c == 0x7f)
      Fail(fmt::format("a string may not hold control character 0x{:02X}", static_cast<unsigned char>(c)));
  return node.Scalar();
}

std::string YamlValue::Enum(const std::vector<std::string>& allowed) const {
  const std::string s = node.IsScalar() ? node.Scalar() : "";
  if (std::find(allowed.begin(), allowed.end(), s) == allowed.end())
    Fail("expected one of " + JoinKeys(allowed) + "; got " + DescribeYaml(node));
  return s;
}

std::vector<YamlValue> YamlValue::Elements() const {
  if (!node.IsSequence()) Fail("expected a list, got " + DescribeYaml(node));
  std::vector<YamlValue> out;
  out.reserve(node.size());
  for (std::size_t i = 0; i < node.size(); ++i) {
    const YAML::Node child = node[i];
    const int child_line = LineOf(child, line);
    out.push_back({file, child, key + "[" + std::to_string(i) + "]", child_line, child_line});
  }
  return out;
}

std::vector<double> YamlValue::Numbers() const {
  std::vector<double> out;
  for (const YamlValue& e : Elements()) out.push_back(e.Number());
  return out;
}

std::vector<double> YamlValue::Vector(std::size_t n) const {
  if (!node.IsSequence() || node.size() != n)
    Fail("expected a list of " + std::to_string(n) + " numbers, got " + DescribeYaml(node) +
         (node.IsSequence() ? " of " + std::to_string(node.size()) : ""));
  return Numbers();
}

std::array<double, 2> YamlValue::Pair() const {
  const std::vector<double> v = Vector(2);
  return {v[0], v[1]};
}

std::vector<std::string> YamlValue::Strings() const {
  std::vector<std::string> out;
  for (const YamlValue& e : Elements()) out.push_back(e.String());
  return out;
}

std::optional<YamlValue> YamlValue::Peek(const std::string& name) const {
  if (!node.IsMap()) return std::nullopt;
  for (auto it = node.begin(); it != node.end(); ++it) {
    if (!it->first.IsScalar() || it->first.Scalar() != name) continue;
    const int name_line = LineOf(it->first, line);
    return YamlValue{file, it->second, Child(name), it->second.IsNull() ? name_line : LineOf(it->second, name_line),
                     name_line};
  }
  return std::nullopt;
}

namespace {

// The entries of a map value; with `allowed`, keys outside it are refused.
std::vector<std::pair<std::string, YamlValue>> ReadEntries(const YamlValue& value,
                                                          const std::vector<std::string>* allowed,
                                                          const std::string& note) {
  const std::string allowed_text = allowed ? JoinKeys(*allowed) : "";
  if (!value.node.IsMap())
    value.Fail((allowed ? "expected a map with keys " + allowed_text : std::string("expected a map")) + "; got " +
               DescribeYaml(value.node));
  std::vector<std::pair<std::string, YamlValue>> entries;
  for (auto it = value.node.begin(); it != value.node.end(); ++it) {
    const YAML::Node key_node = it->first;
    const int key_line = LineOf(key_node, value.line);
    if (!key_node.IsScalar())
      throw ConfigError(value.file, key_line, value.key, "keys must be plain names, got " + DescribeYaml(key_node));
    const std::string name = key_node.Scalar();
    const std::string path = value.Child(name);
    if (allowed && std::find(allowed->begin(), allowed->end(), name) == allowed->end())
      throw ConfigError(value.file, key_line, path,
                        "unknown key '" + name + "'" + note + " (allowed: " + allowed_text + ")");
    for (const auto& entry : entries)
      if (entry.first == name) throw ConfigError(value.file, key_line, path, "duplicate key '" + name + "'");
    // An empty value's mark is wherever the parser stopped (often the next line): use the key's.
    const int line = it->second.IsNull() ? key_line : LineOf(it->second, key_line);
    entries.emplace_back(name, YamlValue{value.file, it->second, path, line, key_line});
  }
  return entries;
}

}  // namespace

std::vector<std::pair<std::string, YamlValue>> YamlValue::Entries() const { return ReadEntries(*this, nullptr, ""); }

YamlMap::YamlMap(const YamlValue& value, const std::vector<std::string>& allowed, const std::string& note)
    : self_(value), entries_(ReadEntries(value, &allowed, note)) {}

const YamlValue* YamlMap::Find(const std::string& name) const {
  for (const auto& [k, v] : entries_)
    if (k == name) return &v;
  return nullptr;
}

std::optional<YamlValue> YamlMap::Get(const std::string& name) const {
  const YamlValue* v = Find(name);
  return v ? std::optional<YamlValue>(*v) : std::nullopt;
}

YamlValue YamlMap::Require(const std::string& name) const {
  const YamlValue* v = Find(name);
  if (!v) throw ConfigError(self_.file, self_.key_line, ChildKey(name), "required key is missing");
  return *v;
}

void YamlMap::RequireKeys(const std::vector<std::string>& names, const std::string& note) const {
  for (const std::string& name : names)
    if (!Find(name)) throw ConfigError(self_.file, self_.key_line, ChildKey(name), "required key is missing" + note);
}

void YamlMap::Fail(const std::string& name, const std::string& detail) const {
  if (const YamlValue* v = Find(name)) v->Fail(detail);
  throw ConfigError(self_.file, self_.key_line, ChildKey(name), detail);
}

YamlDocument ParseYamlDocument(const std::string& file, std::string text) {
  YamlDocument doc;
  doc.file = file;
  doc.text = std::move(text);
  try {
    doc.root = YAML::Load(doc.text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(file, e.mark.line >= 0 ? e.mark.line + 1 : 0, "", "invalid YAML: " + e.msg);
  }
  return doc;
}

YamlDocument LoadYamlDocument(const std::string& path, const std::string& what) {
  namespace fs = std::filesystem;
  std::string text;
  std::error_code ec;
  {
    std::ifstream in(path, std::ios::binary);
    if (!in || fs::is_directory(path, ec))
      throw ConfigError(path, 0, "", fs::exists(path, ec) ? "cannot read the " + what : "no such " + what);
  }
  try {
    // Sized and typed before reading: /dev/zero or a FIFO would never end.
    text = ReadBoundedFile(path, limits::kMaxYamlFileBytes, what);
  } catch (const FileLimitError& e) {
    throw ConfigError(path, 0, "", e.detail());
  } catch (const std::runtime_error&) {
    throw ConfigError(path, 0, "", "read error");
  }
  return ParseYamlDocument(path, std::move(text));
}

}  // namespace umbra
