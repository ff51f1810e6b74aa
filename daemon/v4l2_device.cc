// The real V4L2 system calls: the only place the daemon calls open/ioctl/mmap/poll
// on a video device.
#include "daemon/v4l2_device.h"

#include <fcntl.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

namespace umbra {
namespace {

class SystemV4l2Device final : public V4l2Device {
 public:
  int Open(const std::string& path, int flags) override { return ::open(path.c_str(), flags | O_CLOEXEC); }
  int Close(int fd) override { return ::close(fd); }
  int Ioctl(int fd, unsigned long request, void* arg) override { return ::ioctl(fd, request, arg); }
  void* Mmap(void* addr, size_t length, int prot, int flags, int fd, off_t offset) override {
    return ::mmap(addr, length, prot, flags, fd, offset);
  }
  int Munmap(void* addr, size_t length) override { return ::munmap(addr, length); }
  int Poll(struct pollfd* fds, nfds_t nfds, int timeout_ms) override { return ::poll(fds, nfds, timeout_ms); }
};

}  // namespace

std::unique_ptr<V4l2Device> MakeSystemV4l2Device() { return std::make_unique<SystemV4l2Device>(); }

}  // namespace umbra
