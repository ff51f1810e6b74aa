// umbrad as started by systemd or a shell: a launcher with no library
// dependencies that blocks SIGTERM, SIGINT and SIGHUP and execs the real
// daemon, umbrad-main: installed, it is in LIBEXECDIR/umbra (out of PATH: it
// is not a command of its own), reached from this binary's directory by
// UMBRAD_MAIN_DIR (e.g. ../libexec/umbra); in the build tree it sits in the
// same directory as the launcher, the fallback. The daemon links some 250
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

// Plain C library calls only: without libstdc++ the launcher itself loads in
// about a millisecond, which is the window a signal can still kill it in.
int main(int argc, char** argv) {
  (void)argc;
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGHUP);
  sigprocmask(SIG_BLOCK, &stop_signals, nullptr);

  static const char kName[] = "umbrad-main";
  static const char kInstalled[] = UMBRAD_MAIN_DIR "/";
  char target[PATH_MAX + sizeof kInstalled + sizeof kName];
  std::strcpy(target, kName);
  char self[PATH_MAX];
  const ssize_t n = ::readlink("/proc/self/exe", self, sizeof self - 1);
  if (n > 0) {
    self[n] = '\0';
    char* slash = std::strrchr(self, '/');
    if (slash) {
      slash[1] = '\0';
      std::snprintf(target, sizeof target, "%s%s%s", self, kInstalled, kName);
      if (::access(target, X_OK) != 0) std::snprintf(target, sizeof target, "%s%s", self, kName);
    }
  }
  ::execv(target, argv);
  const int err = errno;
  std::fprintf(stderr, "umbrad: cannot run '%s': %s\n", target, std::strerror(err));
  return 1;
}
