// umbrad-main, the monitoring daemon that the launcher `umbrad`
// (umbrad_launcher.cc) execs with the stop signals blocked (daemon/pipeline.h for what each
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
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <spdlog/spdlog.h>

#include "daemon/logging.h"
#include "daemon/config.h"
#include "daemon/pipeline.h"
#include "daemon/pipeline/albedo_refresh.h"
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

// Thrown from a model load's progress callback once a stop is requested:
// a long build ends between its chunks instead of running to completion.
struct StopRequested {};

// One running camera: its threads, stop flag and health.
struct CameraRun {
  CameraConfig config;
  std::optional<Model> preloaded;  // a model loaded before the start (a reload checks it first)
  std::atomic<bool> stop{false};
  std::atomic<bool> ready{false};
  std::atomic<bool> finished{false};
  std::atomic<bool> loading{true};  // still in the model load: no output file open yet
  std::atomic<int> exit_code{0};
  std::atomic<Clock::rep> last_frame{0};
  std::atomic<bool> albedo_swap{false};  // the albedo refresh saved a model: restart this camera on it
  std::mutex status_mutex;
  std::string status = "starting";
  std::thread thread;
};

void SetStatus(CameraRun* run, const std::string& s) {
  std::lock_guard<std::mutex> lock(run->status_mutex);
  run->status = s;
}

std::string CameraStateDir(const std::string& state_root, const CameraConfig& c) {
  return (fs::path(state_root) / c.name).string();
}

// LoadOrBuildModel that gives up (StopRequested) at its next progress step once `stop` is raised.
Model LoadModelUnlessStopped(const CameraConfig& c, const std::string& dir, const std::atomic<bool>& stop,
                             const std::function<void(const std::string&)>& status) {
  if (stop.load()) throw StopRequested{};
  Model model = LoadOrBuildModel(c, dir, [&](const std::string& s) {
    if (stop.load() || g_stop.load()) throw StopRequested{};
    if (status) status(s);
  });
  if (stop.load() || g_stop.load()) throw StopRequested{};
  return model;
}

// The camera's thread body: model, source, sink, RunCamera; the exit code in run->exit_code.
void RunOneCamera(CameraRun* run, const std::string& state_root) {
  const CameraConfig& c = run->config;
  const std::string dir = CameraStateDir(state_root, c);
  try {
    fs::create_directories(dir);
    Model model = run->preloaded ? std::move(*run->preloaded)
                                 : LoadModelUnlessStopped(c, dir, run->stop, [run](const std::string& s) {
                                     SetStatus(run, s);
                                   });
    run->preloaded.reset();
    std::unique_ptr<FrameSource> source = OpenSource(c);
    if (run->stop.load()) throw StopRequested{};
    StandardSink standard(c, dir);
    MonitorSink sink(c, &standard, g_monitoring);
    // The albedo refresh sees every frame after the other sinks (docs/ALBEDO.md).
    std::optional<AlbedoRefresher> refresher;
    EventSink* top = &sink;
    if (c.albedo.refresh) {
      refresher.emplace(c, SceneModelPath(c, dir), dir, &sink, [run] { run->albedo_swap = true; });
      top = &*refresher;
    }
    run->loading = false;
    RunOptions options;
    options.on_ready = [run] { run->ready = true; };
    options.on_frame = [run] { run->last_frame = Clock::now().time_since_epoch().count(); };
    options.on_status = [run](const std::string& s) { SetStatus(run, s); };
    SetStatus(run, "running on " + source->Describe());
    // SIGTERM and reloads both reach the camera through run->stop (StopAll).
    run->exit_code = RunCamera(c, std::move(model), source.get(), top, run->stop, options);
    refresher.reset();  // a running refresh is cancelled (its longest step is one refactor)
    const bool complete = standard.FinishEventLog();
    const long written = standard.event_log().written();
    if (complete && standard.event_lines_unwritten() == 0) {
      Log()->info("camera '{}': stopped ({} event line(s) written to '{}')", c.name, written,
                  standard.event_log().path());
    } else {
      // The lines still queued went to the log already if they were pushed out;
      // the ones left are lost with this process: that is a failure.
      Log()->error("camera '{}': stopped, but {} event line(s) never reached '{}' ({} written)", c.name,
                   standard.event_lines_unwritten(), standard.event_log().path(), written);
      run->exit_code = std::max(run->exit_code.load(), 1);
    }
  } catch (const StopRequested&) {
    Log()->info("camera '{}': stopped while loading its model", c.name);
  } catch (const ConfigError& e) {
    Log()->error("camera '{}': {}", c.name, e.what());
    run->exit_code = 2;
  } catch (const std::exception& e) {
    Log()->error("camera '{}': {}", c.name, e.what());
    run->exit_code = 1;
  }
  run->loading = false;
  SetStatus(run, "stopped");
  run->finished = true;
}

std::string StateRoot(const DaemonConfig& config) {
  return config.state_dir.empty() ? std::string("umbrad-state") : config.state_dir;
}

bool Selected(const CameraConfig& c, const std::string& only) { return only.empty() || c.name == only; }

// One camera's thread, with its model if one is given (else it loads it).
std::unique_ptr<CameraRun> StartOne(const CameraConfig& c, const std::string& root, std::optional<Model> model) {
  auto run = std::make_unique<CameraRun>();
  run->config = c;
  run->preloaded = std::move(model);
  CameraRun* raw = run.get();
  run->thread = std::thread([raw, root] { RunOneCamera(raw, root); });
  return run;
}

// `models`: one per selected camera, in order (a reload's preloaded ones), or empty.
std::vector<std::unique_ptr<CameraRun>> StartAll(const DaemonConfig& config, const std::string& only,
                                                 std::vector<Model> models = {}) {
  std::vector<std::unique_ptr<CameraRun>> runs;
  std::size_t next_model = 0;
  for (const CameraConfig& c : config.cameras) {
    if (!Selected(c, only)) continue;
    std::optional<Model> model;
    if (next_model < models.size()) model = std::move(models[next_model++]);
    runs.push_back(StartOne(c, StateRoot(config), std::move(model)));
  }
  return runs;
}

// How long a stop waits for a camera still in a step of its model load that
// cannot be interrupted (reading the file, factorising) before the process
// exits without it: nothing of that camera's is open for writing yet.
constexpr std::chrono::milliseconds kLoadingStopWait{250};

// Stops and joins every camera; returns the highest exit code. With
// `may_abandon_loading`, cameras still loading after kLoadingStopWait are
// left (their threads detached); *abandoned counts them.
int StopAll(std::vector<std::unique_ptr<CameraRun>>* runs, bool may_abandon_loading = false, int* abandoned = nullptr) {
  int rc = 0;
  for (auto& r : *runs) r->stop = true;
  const auto deadline = Clock::now() + kLoadingStopWait;
  for (auto& r : *runs) {
    if (may_abandon_loading) {
      while (!r->finished.load() && r->loading.load() && Clock::now() < deadline)
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      if (!r->finished.load() && r->loading.load()) {
        Log()->warn("camera '{}': still in a step of its model load; not waiting for it", r->config.name);
        r->thread.detach();
        if (abandoned) ++*abandoned;
        r.release();  // its thread still uses it; the process exits next
        continue;
      }
    }
    if (r->thread.joinable()) r->thread.join();
    rc = std::max(rc, r->exit_code.load());
  }
  runs->clear();
  return rc;
}

// A reload's models, loaded while the running cameras go on; throws (naming
// the file) if one cannot be loaded, StopRequested on SIGTERM.
std::vector<Model> LoadModelsFor(const DaemonConfig& config, const std::string& only) {
  std::vector<Model> models;
  const std::atomic<bool> never{false};
  for (const CameraConfig& c : config.cameras) {
    if (!Selected(c, only)) continue;
    const std::string dir = CameraStateDir(StateRoot(config), c);
    fs::create_directories(dir);
    try {
      models.push_back(LoadModelUnlessStopped(c, dir, never, {}));
    } catch (const StopRequested&) {
      throw;
    } catch (const std::exception& e) {
      throw std::runtime_error("camera '" + c.name + "': " + e.what());
    }
  }
  return models;
}

int Main(int argc, char** argv) {
  // Before anything slow (parsing, the configuration, models): a SIGTERM at
  // any moment is a clean stop, never the default disposition's kill.
  struct sigaction sa {};
  sa.sa_handler = OnSignal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGHUP, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);
  // The launcher (umbrad_launcher.cc) blocked them across our loading; one
  // that arrived meanwhile is delivered here, to the handler.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGHUP);
  sigprocmask(SIG_UNBLOCK, &stop_signals, nullptr);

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
  if (g_stop.load()) {
    Log()->info("stop requested during the start-up; exiting");
    return 0;
  }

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
    // Short sleeps: a stop is noticed within 10 ms.
    for (int i = 0; i < 10 && !g_stop.load() && !g_reload.load(); ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    if (g_stop.load()) {
      sd_notify(0, "STOPPING=1\nSTATUS=stopping: draining and ending open events");
      Log()->info("stop requested: draining");
      int abandoned = 0;
      rc = StopAll(&runs, /*may_abandon_loading=*/true, &abandoned);
      // A stop by signal is a clean exit; a camera's configuration or runtime failure is not.
      if (abandoned > 0) {
        Log()->info("exiting with {} ({} camera(s) stopped in their model load)", rc, abandoned);
        spdlog::shutdown();
        std::fflush(nullptr);
        std::_Exit(rc);  // the abandoned threads hold no output file; static destructors would race them
      }
      break;
    }
    if (g_reload.exchange(false)) {
      sd_notify(0, "RELOADING=1");
      try {
        DaemonConfig fresh = LoadDaemonConfig(config_path);
        if (!only.empty() && std::none_of(fresh.cameras.begin(), fresh.cameras.end(),
                                          [&](const CameraConfig& c) { return c.name == only; }))
          throw std::runtime_error(config_path + ": no camera named '" + only + "'");
        Log()->info("SIGHUP: '{}' is valid; loading its models before restarting the cameras", config_path);
        // The new models first: a missing or broken one keeps the running pipeline.
        std::vector<Model> models = LoadModelsFor(fresh, only);
        Log()->info("SIGHUP: models ready; restarting the cameras with:\n{}", DescribeConfig(fresh));
        StopAll(&runs);
        config = std::move(fresh);
        runs = StartAll(config, only, std::move(models));
        ready_sent = false;
      } catch (const StopRequested&) {
        Log()->info("SIGHUP: reload abandoned, a stop was requested");
      } catch (const std::exception& e) {
        Log()->error("SIGHUP: new configuration refused, keeping the running one: {}", e.what());
      }
      sd_notify(0, "READY=1");
    }
    // A camera whose albedo refresh saved a model restarts on it (the new
    // model loaded first: one that does not load keeps the running camera).
    for (auto& run : runs) {
      if (g_stop.load() || !run->albedo_swap.exchange(false)) continue;
      const CameraConfig c = run->config;
      try {
        const std::atomic<bool> never{false};
        Model model = LoadModelUnlessStopped(c, CameraStateDir(StateRoot(config), c), never, {});
        std::vector<std::unique_ptr<CameraRun>> old;
        old.push_back(std::move(run));
        StopAll(&old);
        run = StartOne(c, StateRoot(config), std::move(model));
        Log()->info("camera '{}': restarted on its refreshed albedo model", c.name);
      } catch (const StopRequested&) {
        Log()->info("camera '{}': albedo swap abandoned, a stop was requested", c.name);
      } catch (const std::exception& e) {
        Log()->error("camera '{}': the refreshed albedo model does not load, keeping the running camera: {}",
                     c.name, e.what());
      }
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
