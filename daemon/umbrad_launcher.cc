// umbrad as started by systemd or a shell: a launcher with no library
// dependencies that blocks SIGTERM, SIGINT and SIGHUP and execs the real
// daemon, umbrad-main, from the same directory. The daemon links some 250
// shared libraries whose loading takes up to a second on a busy machine;
// a signal in that time would meet the default disposition and kill it.
// A blocked signal stays pending across execve (same pid, so systemd's
// main-pid and NOTIFY_SOCKET bookkeeping are unchanged), and umbrad-main
// unblocks it once its handlers are installed: a stop at any moment is a
// clean one. Exit status 1 (runtime failure) if umbrad-main cannot be run.
#include <limits.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <string>

int main(int argc, char** argv) {
  (void)argc;
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGHUP);
  sigprocmask(SIG_BLOCK, &stop_signals, nullptr);

  char self[PATH_MAX];
  const ssize_t n = ::readlink("/proc/self/exe", self, sizeof self - 1);
  std::string target = "umbrad-main";
  if (n > 0) {
    self[n] = '\0';
    const std::string path(self);
    const std::size_t slash = path.rfind('/');
    target = (slash == std::string::npos ? std::string() : path.substr(0, slash + 1)) + "umbrad-main";
  }
  ::execv(target.c_str(), argv);
  const int err = errno;
  std::fprintf(stderr, "umbrad: cannot run '%s': %s\n", target.c_str(), std::strerror(err));
  return 1;
}
