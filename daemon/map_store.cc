// The differential-map store and its retention (only files the daemon wrote are deleted).
#include "daemon/outputs.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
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

// ---------------------------------------------------------------------------
// MapStore
// ---------------------------------------------------------------------------

std::string RetentionOptions::Check() const {
  std::string errors;
  if (max_files < 1) errors += "retention max_files must be >= 1, got " + std::to_string(max_files) + "\n";
  if (max_bytes < 0) errors += "retention max_bytes must be >= 0, got " + std::to_string(max_bytes) + "\n";
  return errors;
}

MapStore::MapStore(std::string dir, RetentionOptions options) : dir_(std::move(dir)), options_(options), rate_(10) {
  const std::string errors = options_.Check();
  if (!errors.empty()) throw std::invalid_argument("map store '" + dir_ + "': " + errors);
  std::error_code ec;
  fs::create_directories(dir_, ec);
  if (ec) throw std::runtime_error("map store: cannot create directory '" + dir_ + "': " + ec.message());
  canonical_dir_ = fs::canonical(dir_, ec).string();
  if (ec) throw std::runtime_error("map store: cannot resolve directory '" + dir_ + "': " + ec.message());
  std::lock_guard<std::mutex> lock(mutex_);
  LoadManifestLocked();
  EnforceLocked();
  if (manifest_dirty_) SaveManifestLocked();
}

std::string MapStore::manifest_path() const { return (fs::path(canonical_dir_) / kManifestName).string(); }

std::string MapStore::RelativeInside(const std::string& path) const {
  const fs::path p(path);
  const fs::path name = p.filename();
  if (name.empty() || name == "." || name == "..") return "";
  fs::path parent = p.parent_path();
  if (parent.empty()) parent = ".";
  // The parent is resolved (symlinks too), the file name is not: a symlink
  // named inside dir is managed as itself, never as what it points to.
  std::error_code ec;
  const fs::path resolved_parent = fs::weakly_canonical(fs::absolute(parent, ec), ec);
  if (ec) return "";
  const fs::path relative = (resolved_parent / name).lexically_relative(canonical_dir_);
  if (relative.empty() || relative == ".") return "";
  if (*relative.begin() == "..") return "";
  return relative.string();
}

void MapStore::LoadManifestLocked() {
  std::ifstream in(manifest_path());
  if (!in) return;  // first start
  std::string line;
  long line_number = 0;
  std::map<std::string, std::size_t> index;  // relative -> position in entries_
  while (std::getline(in, line)) {
    ++line_number;
    if (line.empty() || line[0] == '#') continue;
    const std::size_t space = line.find(' ');
    long long size = -1;
    std::string relative;
    if (space != std::string::npos && space > 0) {
      const std::from_chars_result r = std::from_chars(line.data(), line.data() + space, size);
      if (r.ec != std::errc() || r.ptr != line.data() + space) size = -1;
      relative = line.substr(space + 1);
    }
    const fs::path rel(relative);
    bool safe = size >= 0 && !relative.empty() && rel.is_relative();
    for (const fs::path& part : rel)
      if (part == "..") safe = false;
    if (safe) safe = RelativeInside((fs::path(canonical_dir_) / rel).string()) == rel.lexically_normal().string();
    if (!safe) {
      Log()->warn("map store '{}': ignoring malformed manifest line {}: '{}'", dir_, line_number, line);
      manifest_dirty_ = true;
      continue;
    }
    std::error_code ec;
    const fs::path full = fs::path(canonical_dir_) / rel;
    const fs::file_status status = fs::symlink_status(full, ec);
    if (ec || !fs::is_regular_file(status)) {
      manifest_dirty_ = true;  // gone: forget it
      continue;
    }
    const std::uintmax_t actual = fs::file_size(full, ec);
    if (ec || static_cast<long long>(actual) != size) {
      Log()->warn("map store '{}': '{}' changed size since it was written ({} -> {} bytes); no longer managed",
                  dir_, relative, size, ec ? -1LL : static_cast<long long>(actual));
      manifest_dirty_ = true;
      continue;
    }
    const std::string key = rel.lexically_normal().string();
    auto it = index.find(key);
    if (it != index.end()) {  // duplicate line: the later one wins
      bytes_ -= entries_[it->second].size;
      entries_[it->second].size = -1;  // tombstone, removed below
      manifest_dirty_ = true;
    }
    index[key] = entries_.size();
    entries_.push_back({key, size});
    bytes_ += size;
  }
  entries_.erase(std::remove_if(entries_.begin(), entries_.end(), [](const Entry& e) { return e.size < 0; }),
                 entries_.end());
  Log()->info("map store '{}': {} map file(s), {} bytes managed from the manifest", dir_, entries_.size(), bytes_);
}

void MapStore::EnforceLocked() {
  // The newest file always stays: it was just written and is what a user
  // looking at the directory wants to see.
  while (entries_.size() > 1 &&
         (static_cast<long>(entries_.size()) > options_.max_files || bytes_ > options_.max_bytes)) {
    const Entry oldest = entries_.front();
    entries_.pop_front();
    bytes_ -= oldest.size;
    manifest_dirty_ = true;
    const fs::path full = fs::path(canonical_dir_) / oldest.relative;
    std::error_code ec;
    const fs::file_status status = fs::symlink_status(full, ec);
    if (ec || !fs::exists(status)) continue;  // already gone
    if (!fs::is_regular_file(status)) {
      Log()->warn("map store '{}': '{}' is no longer a regular file; not deleting it", dir_, oldest.relative);
      continue;
    }
    const std::uintmax_t actual = fs::file_size(full, ec);
    if (ec || static_cast<long long>(actual) != oldest.size) {
      Log()->warn("map store '{}': '{}' changed size since it was written; not deleting it", dir_, oldest.relative);
      continue;
    }
    if (!fs::remove(full, ec) || ec) {
      long suppressed = 0;
      if (rate_.ShouldLog("remove", &suppressed))
        Log()->error("map store '{}': cannot delete '{}': {}{}", dir_, oldest.relative,
                     ec ? ec.message() : std::string("not found"), SuppressedSuffix(suppressed));
      continue;
    }
    ++deleted_;
    Log()->debug("map store '{}': deleted '{}' ({} bytes)", dir_, oldest.relative, oldest.size);
  }
}

void MapStore::SaveManifestLocked() {
  std::string text = "# umbrad manifest v1: SIZE RELATIVE_PATH, oldest first; only these files are ever deleted\n";
  for (const Entry& e : entries_) text += std::to_string(e.size) + " " + e.relative + "\n";
  try {
    WriteFileAtomically(manifest_path(), text.data(), text.size());
    manifest_dirty_ = false;
  } catch (const std::exception& error) {
    // Kept dirty: the next Add writes it again.
    long suppressed = 0;
    if (rate_.ShouldLog("manifest", &suppressed))
      Log()->error("map store '{}': cannot write the manifest: {}{}", dir_, error.what(), SuppressedSuffix(suppressed));
  }
}

void MapStore::Add(const std::string& path) {
  try {
    const std::string relative = RelativeInside(path);
    std::lock_guard<std::mutex> lock(mutex_);
    if (relative.empty() || relative.find('\n') != std::string::npos) {
      Log()->warn("map store '{}': refusing '{}': not a file inside the directory", dir_, path);
      return;
    }
    const std::string manifest = kManifestName;
    if (relative == manifest || relative == manifest + ".tmp") {
      Log()->warn("map store '{}': refusing to manage its own manifest", dir_);
      return;
    }
    const fs::path full = fs::path(canonical_dir_) / relative;
    std::error_code ec;
    if (!fs::is_regular_file(fs::symlink_status(full, ec)) || ec) {
      Log()->warn("map store '{}': refusing '{}': not an existing regular file", dir_, path);
      return;
    }
    const long long size = static_cast<long long>(fs::file_size(full, ec));
    if (ec) {
      Log()->warn("map store '{}': refusing '{}': {}", dir_, path, ec.message());
      return;
    }
    for (auto it = entries_.begin(); it != entries_.end(); ++it) {
      if (it->relative == relative) {
        bytes_ -= it->size;
        entries_.erase(it);
        break;
      }
    }
    entries_.push_back({relative, size});
    bytes_ += size;
    EnforceLocked();
    SaveManifestLocked();
  } catch (const std::exception& error) {
    // Add runs in the frame loop: report, never throw.
    Log()->error("map store '{}': recording '{}' failed: {}", dir_, path, error.what());
  }
}

long MapStore::files() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<long>(entries_.size());
}

long long MapStore::bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return bytes_;
}

long MapStore::deleted() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return deleted_;
}

}  // namespace umbra
