// Whole-file writes that never leave a half-written file behind: the bytes
// go to PATH.tmp in the same directory (created fresh: a stale one is
// removed first, never followed if a symlink), which is fsynced and renamed
// over PATH only once fully written and closed; on any failure PATH.tmp is
// removed and the old PATH (if any) stays. Only regular files are written:
// a PATH that is a directory, a device node, a FIFO, a socket or a symlink
// to one of those is refused. Parent directories are never created.
// Thread-safe; writers of the same path within one process take turns (the
// last one's bytes win). Two processes writing one path are not
// coordinated (each umbrad instance has its own state and cache directory).
#pragma once

#include <cstddef>
#include <string>

namespace umbra {

// Throws std::runtime_error naming `path` and the cause (e.g. disk full, not a regular file).
void WriteFileAtomically(const std::string& path, const void* data, std::size_t size);

// Throws std::runtime_error naming `path` if it exists and is not a regular
// file (following symlinks); for writers that cannot go through
// WriteFileAtomically, to check before they start.
void CheckWritableRegularPath(const std::string& path);

}  // namespace umbra
