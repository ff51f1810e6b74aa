// The system calls V4L2 capture makes, behind one small interface so that the
// capture code (daemon/v4l2_capture.h) can be driven by an emulated device in
// tests (tests/daemon/emulated_v4l2.h) exactly as it is by the kernel.
//
// Every method mirrors its libc counterpart: same arguments, same return value
// and errno on failure. EINTR is returned to the caller (not retried here), so
// the emulated and the real device behave alike; the caller retries.
// Thread-safety: as the underlying calls (the system device is stateless).
#pragma once

#include <poll.h>
#include <sys/types.h>

#include <cstddef>
#include <memory>
#include <string>

namespace umbra {

class V4l2Device {
 public:
  virtual ~V4l2Device() = default;
  // Like ::open: a file descriptor, or -1 with errno set.
  virtual int Open(const std::string& path, int flags) = 0;
  // Like ::close: 0, or -1 with errno set.
  virtual int Close(int fd) = 0;
  // Like ::ioctl: >= 0 (usually 0), or -1 with errno set.
  virtual int Ioctl(int fd, unsigned long request, void* arg) = 0;
  // Like ::mmap: the mapping, or MAP_FAILED with errno set.
  virtual void* Mmap(void* addr, size_t length, int prot, int flags, int fd, off_t offset) = 0;
  // Like ::munmap: 0, or -1 with errno set.
  virtual int Munmap(void* addr, size_t length) = 0;
  // Like ::poll: the number of ready descriptors, 0 on timeout, or -1 with errno set.
  virtual int Poll(struct pollfd* fds, nfds_t nfds, int timeout_ms) = 0;
};

// The real system calls.
std::unique_ptr<V4l2Device> MakeSystemV4l2Device();

}  // namespace umbra
