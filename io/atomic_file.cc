#include "io/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <functional>
#include <mutex>
#include <stdexcept>

namespace umbra {
namespace {

const char* KindOf(mode_t mode) {
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a regular file";
}

std::string Errno(int err) { return std::strerror(err); }

// Writers of one path in this process take turns: each would otherwise
// remove the other's PATH.tmp as stale and fail its rename (four cameras
// forming the same noise-propagation cache file did). Striped by the
// path's hash, so the set of locks stays fixed however many paths a run
// writes; two paths sharing a stripe only wait for each other.
std::mutex& LockFor(const std::string& path) {
  static std::array<std::mutex, 64> stripes;
  return stripes[std::hash<std::string>{}(path) % stripes.size()];
}

}  // namespace

void CheckWritableRegularPath(const std::string& path) {
  struct stat st;
  // stat follows symlinks: a link to a device or FIFO is refused like the thing itself.
  if (::stat(path.c_str(), &st) == 0 && !S_ISREG(st.st_mode))
    throw std::runtime_error("refusing to write '" + path + "': it is " + KindOf(st.st_mode) +
                             ", not a regular file");
}

void WriteFileAtomically(const std::string& path, const void* data, std::size_t size) {
  CheckWritableRegularPath(path);
  const std::lock_guard<std::mutex> turn(LockFor(path));
  const std::string tmp = path + ".tmp";
  // A stale PATH.tmp (a crash) or something planted there (a FIFO would block
  // the open, a symlink would redirect it) goes first; O_EXCL|O_NOFOLLOW then
  // guarantee a fresh regular file of our own.
  if (::unlink(tmp.c_str()) != 0 && errno != ENOENT && errno != ENOTDIR)
    throw std::runtime_error("cannot remove the stale '" + tmp + "' to write '" + path + "': " + Errno(errno));
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0666);
  if (fd < 0) throw std::runtime_error("cannot create '" + tmp + "' to write '" + path + "': " + Errno(errno));
  auto fail = [&](const std::string& what, int err) {
    ::close(fd);
    ::unlink(tmp.c_str());
    throw std::runtime_error(what + " '" + tmp + "' while writing '" + path + "': " + Errno(err));
  };
  const char* bytes = static_cast<const char*>(data);
  for (std::size_t done = 0; done < size;) {
    const ssize_t n = ::write(fd, bytes + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) fail("write error (disk full?) on", n < 0 ? errno : EIO);
    done += static_cast<std::size_t>(n);
  }
  // On disk before the rename makes it visible: a crash leaves the old file or the new one, never an empty one.
  if (::fsync(fd) != 0) fail("fsync failed on", errno);
  if (::close(fd) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw std::runtime_error("close failed on '" + tmp + "' while writing '" + path + "': " + Errno(err));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw std::runtime_error("cannot rename '" + tmp + "' to '" + path + "': " + Errno(err));
  }
  // The rename itself durable too; a directory that cannot be synced is not an error of the write.
  std::string dir = std::filesystem::path(path).parent_path().string();
  if (dir.empty()) dir = ".";
  const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd >= 0) {
    ::fsync(dir_fd);
    ::close(dir_fd);
  }
}

}  // namespace umbra
