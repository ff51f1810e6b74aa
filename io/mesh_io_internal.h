// Helpers shared by the mesh readers and writers behind io/mesh_io.h
// (obj_io.cc, ply_io.cc, bunny_js.cc, mesh_io.cc); not part of io's
// interface. Errors: std::runtime_error starting with the file name.
// Thread-compatible.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace umbra::mesh_io_internal {

// Throws std::runtime_error "PATH: WHAT" / "PATH:LINE: WHAT".
[[noreturn]] void Fail(const std::string& path, const std::string& what);
[[noreturn]] void FailAt(const std::string& path, int line, const std::string& what);

// The whole file as bytes; Fail()s naming the file when it cannot be read.
std::string ReadWholeFile(const std::string& path);
// ASCII lower case.
std::string Lower(std::string s);
// The token in single quotes, shortened for messages.
std::string Quoted(std::string_view s);
// Locale-independent number parsing of a whole token ("+" prefix allowed); false if it is not one.
bool ParseDouble(std::string_view s, double* out);
bool ParseInt(std::string_view s, long long* out);
// Blank characters of the text formats (space, tab, CR, FF, VT; not newline).
bool IsSpace(char c);
// The non-blank tokens of a line (spaces, tabs, CR).
std::vector<std::string_view> SplitWhitespace(std::string_view line);

}  // namespace umbra::mesh_io_internal
