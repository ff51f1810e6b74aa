// Strict reading of YAML configuration files: the one implementation behind
// scene files (io/scene_file.h), recording.yaml (io/recording.h), sequence
// specs (cli/sequence.h) and the daemon configuration (daemon/config.h).
//
// Every problem is a ConfigError (io/scene_file.h) whose message reads
//   FILE:LINE: KEY: what is wrong
// with LINE 1-based and KEY the dotted path of the value, such as
// `cameras[1].detection.false_alarm`. Unknown keys are errors that list the
// allowed ones, a key given twice is an error, wrong types are errors and a
// quoted scalar ("1.5") is a string, never a number or a boolean: a typo never
// falls back to a default.
//
// Typical use:
//   const YamlDocument doc = LoadYamlDocument(path);
//   const YamlMap top(doc.Root(), {"fps", "frames"});
//   const double fps = top.Require("fps").Number();
//   if (const auto frames = top.Get("frames")) count = frames->Integer(1, 1000000);
//
// Values copy their file name and key; they are cheap enough for
// configuration files, not meant for bulk data. Thread-compatible.
#pragma once

#include <array>
#include <climits>
#include <cstddef>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "io/config_error.h"

namespace umbra {

// One node of a document, with the file it came from, the dotted key path that
// leads to it and where it is. The accessors check the type and throw
// ConfigError at `line` naming `key`.
struct YamlValue {
  std::string file;  // the document's file name, for messages
  YAML::Node node;
  std::string key;   // dotted key path, e.g. "surfaces[1].albedo"; empty = the whole document
  int line = 0;      // 1-based line of the value (of its key when the value has no position); 0 = unknown
  int key_line = 0;  // 1-based line of the key naming the value (of the item, for list items)

  // The document's root (key "", line of the root node or 1, key_line 1).
  static YamlValue Root(const std::string& file, const YAML::Node& root);

  // Throws ConfigError(file, line, key, detail).
  [[noreturn]] void Fail(const std::string& detail) const;
  // Throws ConfigError(file, key_line, key, detail): for problems with the key itself.
  [[noreturn]] void FailAtKey(const std::string& detail) const;

  bool IsNull() const { return !node.IsDefined() || node.IsNull(); }

  // A finite number ("expected a number, got 'fast'").
  double Number() const;
  // An integer in [lo, hi] (decimal, optional sign; "1.0" and "1e3" are not integers).
  long long Integer(long long lo, long long hi) const;
  int Int(int lo = INT_MIN, int hi = INT_MAX) const { return static_cast<int>(Integer(lo, hi)); }
  // true / false (also the YAML 1.1 spellings yes/no/on/off).
  bool Boolean() const;
  // A non-empty scalar, quoted or not, without control characters (tab and newline allowed).
  std::string String() const;
  // One of `allowed` ("expected one of a, b, c; got 'x'").
  std::string Enum(const std::vector<std::string>& allowed) const;

  // The items of a list, with keys "KEY[i]".
  std::vector<YamlValue> Elements() const;
  // A list of numbers of any length.
  std::vector<double> Numbers() const;
  // A list of exactly n numbers ("expected a list of 3 numbers, got ...").
  std::vector<double> Vector(std::size_t n) const;
  // A list of exactly two numbers.
  std::array<double, 2> Pair() const;
  // A list of non-empty strings (possibly empty).
  std::vector<std::string> Strings() const;

  // The entries of a map whose keys are data rather than a schema (such as
  // V4L2 control names; the caller checks them), in file order, with keys
  // "KEY.name". Throws for a value that is not a map, a key that is not a
  // plain name or a key given twice.
  std::vector<std::pair<std::string, YamlValue>> Entries() const;

  // The entry `name` of this map without checking the others (for a key that
  // decides which siblings are allowed, like a sequence spec's `kind`);
  // nullopt when this is not a map or has no such key.
  std::optional<YamlValue> Peek(const std::string& name) const;

  // "KEY.name", or "name" for the document.
  std::string Child(const std::string& name) const { return key.empty() ? name : key + "." + name; }
};

// A node described for messages: "nothing", "a map", "a list", 'text' for a
// plain scalar, the string "text" for a quoted one (long scalars shortened).
std::string DescribeYaml(const YAML::Node& node);

// "a, b, c".
std::string JoinKeys(const std::vector<std::string>& keys);

// The entries of a map value, checked against the allowed keys on
// construction: not a map ("expected a map with keys a, b; got a list"), a key
// that is not a plain name, an unknown key ("unknown key 'K'NOTE (allowed: a,
// b)") or a key given twice ("duplicate key 'K'") throws ConfigError at the
// offending line. `note` qualifies the unknown-key message, e.g. " for kind
// drift".
class YamlMap {
 public:
  YamlMap(const YamlValue& value, const std::vector<std::string>& allowed, const std::string& note = "");

  bool Has(const std::string& name) const { return Find(name) != nullptr; }
  std::optional<YamlValue> Get(const std::string& name) const;
  // The entry; if absent throws "required key is missing" at the map's key line.
  YamlValue Require(const std::string& name) const;
  // Throws for the first of `names` that is absent: "required key is missing" + note.
  void RequireKeys(const std::vector<std::string>& names, const std::string& note = "") const;
  // Throws ConfigError for the entry `name`: at its value if present, else at the map.
  [[noreturn]] void Fail(const std::string& name, const std::string& detail) const;

  const YamlValue& self() const { return self_; }
  std::string ChildKey(const std::string& name) const { return self_.Child(name); }
  // In file order.
  const std::vector<std::pair<std::string, YamlValue>>& entries() const { return entries_; }

 private:
  const YamlValue* Find(const std::string& name) const;

  YamlValue self_;
  std::vector<std::pair<std::string, YamlValue>> entries_;
};

// A whole file: its text and its parse.
struct YamlDocument {
  std::string file;
  std::string text;
  YAML::Node root;

  bool empty() const { return !root.IsDefined() || root.IsNull(); }
  YamlValue Root() const { return YamlValue::Root(file, root); }
};

// Reads and parses `path`. Throws ConfigError "FILE: no such WHAT", "FILE:
// cannot read the WHAT" or "FILE:LINE: invalid YAML: ...". An empty file gives
// an empty() document (each caller says what it should have held).
YamlDocument LoadYamlDocument(const std::string& path, const std::string& what = "file");
// Parses `text` as if read from `file`. Throws ConfigError for invalid YAML.
YamlDocument ParseYamlDocument(const std::string& file, std::string text);

}  // namespace umbra
