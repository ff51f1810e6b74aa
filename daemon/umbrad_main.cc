// umbrad: the monitoring daemon (daemon/pipeline.h for what each
// frame goes through). One process runs every camera of one configuration
// file (daemon/config.h), each in its own threads.
//
//   umbrad --config FILE [--camera NAME] [--log-level L]
//   umbrad --check-config FILE      validate, print the effective configuration, exit
//
// Exit status: 0 = stopped by SIGTERM/SIGINT or every recording ended;
// 1 = a runtime failure (model, source); 2 = a configuration error (the
// systemd unit does not restart on 2: RestartPreventExitStatus=2).
// Signals: SIGTERM/SIGINT drain the queues, end open events and exit 0;
// SIGHUP reloads the configuration (a bad file is refused, the running one
// kept). Under systemd (NOTIFY_SOCKET set) it sends READY=1 once every
// camera has its model and a first good frame, STATUS= lines, and
// WATCHDOG=1 only while frames are flowing.
#include <signal.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <spdlog/spdlog.h>

#include "daemon/logging.h"
#include "daemon/config.h"
#include "daemon/pipeline.h"
#include "daemon/pipeline/monitor_sink.h"
#include "daemon/source.h"
#include "io/scene_file.h"

namespace umbra {
namespace {
namespace fs = std::filesystem;

std::atomic<bool> g_stop{false};
std::atomic<bool> g_reload{false};
Monitoring* g_monitoring = nullptr;  // MQTT and /metrics (daemon/pipeline/monitor_sink.h); set in Main

void OnSignal(int sig) {
  if (sig == SIGHUP)
    g_reload = true;
  else
    g_stop = true;
}

std::shared_ptr<spdlog::logger> Log() { return spdlog::get("umbrad"); }

using Clock = std::chrono::steady_clock;

// One running camera: its threads, stop flag and health.
struct CameraRun {
  CameraConfig config;
  std::atomic<bool> stop{false};
  std::atomic<bool> ready{false};
  std::atomic<bool> finished{false};
  std::atomic<int> exit_code{0};
  std::atomic<Clock::rep> last_frame{0};
  std::mutex status_mutex;
  std::string status = "starting";
  std::thread thread;
};

void SetStatus(CameraRun* run, const std::string& s) {
  std::lock_guard<std::mutex> lock(run->status_mutex);
  run->status = s;
}

void StartCamera(CameraRun* run, const std::string& state_root) {
  run->thread = std::thread([run, state_root] {
    const CameraConfig& c = run->config;
    const std::string dir = (fs::path(state_root) / c.name).string();
    try {
      fs::create_directories(dir);
      Model model = LoadOrBuildModel(c, dir, [run](const std::string& s) { SetStatus(run, s); });
      std::unique_ptr<FrameSource> source = OpenSource(c);
      StandardSink standard(c, dir, /*keep_results=*/false);
      MonitorSink sink(c, &standard, g_monitoring);
      RunOptions options;
      options.on_ready = [run] { run->ready = true; };
      options.on_frame = [run] { run->last_frame = Clock::now().time_since_epoch().count(); };
      options.on_status = [run](const std::string& s) { SetStatus(run, s); };
      SetStatus(run, "running on " + source->Describe());
      // SIGTERM and reloads both reach the camera through run->stop (StopAll).
      const int rc = RunCamera(c, std::move(model), source.get(), &sink, run->stop, options);
      run->exit_code = rc;
      Log()->info("camera '{}': stopped ({} events written to '{}')", c.name, standard.events_written(),
                  standard.event_log().path());
    } catch (const ConfigError& e) {
      Log()->error("camera '{}': {}", c.name, e.what());
      run->exit_code = 2;
    } catch (const std::exception& e) {
      Log()->error("camera '{}': {}", c.name, e.what());
      run->exit_code = 1;
    }
    SetStatus(run, "stopped");
    run->finished = true;
  });
}

std::string StateRoot(const DaemonConfig& config) {
  return config.state_dir.empty() ? std::string("umbrad-state") : config.state_dir;
}

std::vector<std::unique_ptr<CameraRun>> StartAll(const DaemonConfig& config, const std::string& only) {
  std::vector<std::unique_ptr<CameraRun>> runs;
  for (const CameraConfig& c : config.cameras) {
    if (!only.empty() && c.name != only) continue;
    auto run = std::make_unique<CameraRun>();
    run->config = c;
    StartCamera(run.get(), StateRoot(config));
    runs.push_back(std::move(run));
  }
  return runs;
}

int StopAll(std::vector<std::unique_ptr<CameraRun>>* runs) {
  int rc = 0;
  for (auto& r : *runs) r->stop = true;
  for (auto& r : *runs) {
    if (r->thread.joinable()) r->thread.join();
    rc = std::max(rc, r->exit_code.load());
  }
  runs->clear();
  return rc;
}

int Main(int argc, char** argv) {
  CLI::App app{"umbrad: watches cameras and reports what changed in the light around a known object"};
  std::string config_path, check_path, only, level;
  app.add_option("-c,--config", config_path, "configuration file (YAML)");
  app.add_option("--check-config", check_path, "validate FILE, print the effective configuration and exit");
  app.add_option("--camera", only, "run only the camera with this name");
  app.add_option("--log-level", level, "trace, debug, info, warn, error (overrides the file)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  SetupLogging(level, "umbrad");
  if (!check_path.empty()) {
    try {
      const DaemonConfig config = LoadDaemonConfig(check_path);
      std::printf("%s", DescribeConfig(config).c_str());
      std::fprintf(stderr, "%s: configuration is valid (%zu camera%s)\n", check_path.c_str(), config.cameras.size(),
                   config.cameras.size() == 1 ? "" : "s");
      return 0;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "%s\n", e.what());
      return 2;
    }
  }
  if (config_path.empty()) {
    std::fprintf(stderr, "umbrad: give --config FILE (or --check-config FILE)\n");
    return 2;
  }
  DaemonConfig config;
  try {
    config = LoadDaemonConfig(config_path);
  } catch (const std::exception& e) {
    Log()->error("{}", e.what());
    return 2;
  }
  if (level.empty()) spdlog::set_level(spdlog::level::from_str(LogLevelName(config.log_level)));
  if (!only.empty() && std::none_of(config.cameras.begin(), config.cameras.end(),
                                    [&](const CameraConfig& c) { return c.name == only; })) {
    Log()->error("{}: no camera named '{}'", config_path, only);
    return 2;
  }
  Log()->info("umbrad starting with '{}', state in '{}'; effective configuration:\n{}", config_path,
              StateRoot(config), DescribeConfig(config));

  struct sigaction sa {};
  sa.sa_handler = OnSignal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGHUP, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);

  // Kept across SIGHUP reloads: mqtt: and metrics: changes take a restart.
  std::unique_ptr<Monitoring> monitoring;
  try {
    monitoring = std::make_unique<Monitoring>(config);
  } catch (const std::exception& e) {
    Log()->error("{}", e.what());
    return 1;
  }
  g_monitoring = monitoring.get();
  std::uint64_t watchdog_us = 0;
  const bool watchdog = sd_watchdog_enabled(0, &watchdog_us) > 0;
  auto runs = StartAll(config, only);
  bool ready_sent = false;
  auto last_status = Clock::now() - std::chrono::hours(1);
  int rc = 0;
  while (true) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (g_stop.load()) {
      sd_notify(0, "STOPPING=1\nSTATUS=stopping: draining and ending open events");
      Log()->info("stop requested: draining");
      rc = StopAll(&runs);
      // A stop by signal is a clean exit; a camera's configuration or runtime failure is not.
      break;
    }
    if (g_reload.exchange(false)) {
      sd_notify(0, "RELOADING=1");
      try {
        DaemonConfig fresh = LoadDaemonConfig(config_path);
        Log()->info("SIGHUP: '{}' is valid; restarting the cameras with it:\n{}", config_path, DescribeConfig(fresh));
        StopAll(&runs);
        config = std::move(fresh);
        runs = StartAll(config, only);
        ready_sent = false;
      } catch (const std::exception& e) {
        Log()->error("SIGHUP: new configuration refused, keeping the running one: {}", e.what());
      }
      sd_notify(0, "READY=1");
    }
    const bool all_finished =
        std::all_of(runs.begin(), runs.end(), [](const auto& r) { return r->finished.load(); });
    if (all_finished) {
      rc = StopAll(&runs);
      Log()->info("every camera has stopped (end of the recordings or failures); exiting with {}", rc);
      break;
    }
    const bool all_ready = std::all_of(runs.begin(), runs.end(), [](const auto& r) { return r->ready.load(); });
    if (all_ready && !ready_sent) {
      ready_sent = true;
      sd_notify(0, "READY=1\nSTATUS=running: models ready and frames arriving");
      Log()->info("ready: every camera has its model and a first good frame");
    }
    if (watchdog) {
      // WATCHDOG=1 only while every camera delivers frames: a stalled camera
      // (not a lost one, which reconnects on its own) lets systemd restart us.
      const auto now = Clock::now().time_since_epoch().count();
      const auto limit = std::chrono::duration_cast<Clock::duration>(std::chrono::microseconds(watchdog_us / 2)).count();
      const bool flowing = std::all_of(runs.begin(), runs.end(), [&](const auto& r) {
        const auto last = r->last_frame.load();
        return r->finished.load() || !r->ready.load() || (last != 0 && now - last < limit);
      });
      if (flowing) sd_notify(0, "WATCHDOG=1");
    }
    if (Clock::now() - last_status > std::chrono::seconds(5)) {
      last_status = Clock::now();
      std::string s;
      for (auto& r : runs) {
        std::lock_guard<std::mutex> lock(r->status_mutex);
        s += (s.empty() ? "" : "; ") + r->config.name + ": " + r->status;
      }
      sd_notify(0, ("STATUS=" + s).c_str());
    }
  }
  return rc;
}

}  // namespace
}  // namespace umbra

int main(int argc, char** argv) { return umbra::Main(argc, argv); }
