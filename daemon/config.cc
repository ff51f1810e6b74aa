#include "daemon/config.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <system_error>

#include <spdlog/fmt/fmt.h>
#include <yaml-cpp/yaml.h>

#include "io/strict_yaml.h"

namespace umbra {

namespace fs = std::filesystem;

namespace {

// Each closed set's spellings, in the order the schema lists them.
template <class E>
using NameTable = std::vector<std::pair<const char*, E>>;

const NameTable<ReferencePolicy> kReferencePolicies = {{"fixed", ReferencePolicy::kFixed},
                                                       {"file", ReferencePolicy::kFile},
                                                       {"ema", ReferencePolicy::kEma},
                                                       {"lag", ReferencePolicy::kLag}};
const NameTable<MapsWrite> kMapsWrites = {
    {"none", MapsWrite::kNone}, {"all", MapsWrite::kAll}, {"every", MapsWrite::kEvery}, {"events", MapsWrite::kEvents}};
const NameTable<FilterOptions::Kind> kFilterKinds = {
    {"none", FilterOptions::Kind::kNone}, {"mean", FilterOptions::Kind::kMean}, {"kalman", FilterOptions::Kind::kKalman}};
const NameTable<RobustMode> kRobustModes = {
    {"none", RobustMode::kNone}, {"clip", RobustMode::kClip}, {"irls", RobustMode::kIrls}};
const NameTable<LogLevel> kLogLevels = {{"trace", LogLevel::kTrace},
                                        {"debug", LogLevel::kDebug},
                                        {"info", LogLevel::kInfo},
                                        {"warn", LogLevel::kWarn},
                                        {"error", LogLevel::kError}};

template <class E>
const char* NameOf(const NameTable<E>& table, E value) {
  for (const auto& [name, v] : table)
    if (v == value) return name;
  std::fprintf(stderr, "umbrad config: an enum value outside its table (%d)\n", static_cast<int>(value));
  std::abort();  // a programming bug: a table misses an enumerator
}

// The value spelled at `v`; a ConfigError naming the allowed spellings otherwise (strict_yaml's Enum).
template <class E>
E ParseEnum(const YamlValue& v, const NameTable<E>& table) {
  std::vector<std::string> allowed;
  for (const auto& entry : table) allowed.push_back(entry.first);
  const std::string name = v.Enum(allowed);
  for (const auto& [n, value] : table)
    if (name == n) return value;
  return table.front().second;  // not reached: Enum throws for anything outside `allowed`
}

}  // namespace

const char* ReferencePolicyName(ReferencePolicy policy) { return NameOf(kReferencePolicies, policy); }
const char* MapsWriteName(MapsWrite write) { return NameOf(kMapsWrites, write); }
const char* FilterKindName(FilterOptions::Kind kind) { return NameOf(kFilterKinds, kind); }
const char* LogLevelName(LogLevel level) { return NameOf(kLogLevels, level); }
std::vector<std::string> NearFieldConfig::Check() const {
  std::vector<std::string> e = model.Check();
  if (!(min_log_lr > 0) || !std::isfinite(min_log_lr)) e.push_back("min_log_lr must be finite and > 0");
  if (!(environment_scale > 0) || !std::isfinite(environment_scale)) e.push_back("environment_scale must be finite and > 0");
  return e;
}
std::vector<std::string> AlbedoRefreshOptions::Check() const {
  std::vector<std::string> e;
  if (frames < 2) e.push_back("frames must be >= 2 (one lighting cannot tell albedo from shading)");
  if (!(sample_every_s > 0) || !std::isfinite(sample_every_s)) e.push_back("sample_every_s must be finite and > 0");
  if (quiet_frames < 1) e.push_back("quiet_frames must be >= 1");
  if (!(min_diversity >= 0 && min_diversity <= 1)) e.push_back("min_diversity must be in [0, 1]");
  if (!(every_s > 0) || !std::isfinite(every_s)) e.push_back("every_s must be finite and > 0");
  if (iterations < 1) e.push_back("iterations must be >= 1");
  if (!(mean_albedo > 0 && mean_albedo <= 1)) e.push_back("mean_albedo must be in (0, 1]");
  if (!(min_improvement >= 0 && min_improvement < 1)) e.push_back("min_improvement must be in [0, 1)");
  return e;
}
std::vector<std::string> UnexplainedOptions::Check() const {
  std::vector<std::string> e;
  if (!(max_explained > 0 && max_explained <= 1)) e.push_back("max_explained must be in (0, 1]");
  if (!(region_level > 0) || !std::isfinite(region_level)) e.push_back("region_level must be finite and > 0");
  if (min_region_pixels < 1) e.push_back("min_region_pixels must be >= 1");
  if (!(min_score > 0) || !std::isfinite(min_score)) e.push_back("min_score must be finite and > 0");
  if (min_frames < 1) e.push_back("min_frames must be >= 1");
  return e;
}
const char* RobustModeName(RobustMode mode) { return NameOf(kRobustModes, mode); }

bool ParseFilterKind(const std::string& name, FilterOptions::Kind* kind) {
  for (const auto& [n, value] : kFilterKinds)
    if (name == n) {
      *kind = value;
      return true;
    }
  return false;
}

V4l2Options CameraConfig::v4l2_options() const {
  V4l2Options o = v4l2;
  o.device = v4l2_path();
  o.fps = fps;
  return o;
}

bool CameraConfig::is_v4l2() const { return source.rfind("v4l2:", 0) == 0; }

bool CameraConfig::is_ip() const {
  return source.rfind("rtsp://", 0) == 0 || source.rfind("http://", 0) == 0 || source.rfind("https://", 0) == 0;
}

std::string CameraConfig::v4l2_path() const { return is_v4l2() ? source.substr(5) : std::string(); }

namespace {

constexpr const char* kV4l2Prefix = "v4l2:";

// The keys of `defaults:`; a camera entry takes these and `name`.
const std::vector<std::string> kCameraKeys = {"scene",     "model",  "source",  "fps",       "realtime",
                                              "loop",      "v4l2",   "reconnect", "reference", "gain",
                                              "filter",    "detection", "events", "maps",      "hooks",
                                              "status",    "queue",  "camera_moved", "regularization", "noise",
                                              "unexplained", "near_field", "albedo", "mqtt", "credentials_file"};

// --- value checks (the type checks are strict_yaml's; these add the ranges) ---

double Positive(const YamlValue& v) {
  const double x = v.Number();
  if (!(x > 0)) v.Fail("must be > 0, got " + DescribeYaml(v.node));
  return x;
}

double NonNegative(const YamlValue& v) {
  const double x = v.Number();
  if (!(x >= 0)) v.Fail("must be >= 0, got " + DescribeYaml(v.node));
  return x;
}

long long IntegerAtLeast(const YamlValue& v, long long lo, long long hi) {
  const long long x = v.Integer(LLONG_MIN, LLONG_MAX);
  if (x < lo) v.Fail("must be >= " + std::to_string(lo) + ", got " + DescribeYaml(v.node));
  if (x > hi) v.Fail("must be <= " + std::to_string(hi) + ", got " + DescribeYaml(v.node));
  return x;
}

int IntAtLeast(const YamlValue& v, int lo) { return static_cast<int>(IntegerAtLeast(v, lo, INT_MAX)); }

std::string Resolve(const fs::path& dir, const std::string& path) {
  const fs::path p(path);
  return (p.is_absolute() ? p : dir / p).lexically_normal().string();
}

// A path to a file that must exist now (the daemon reads it at start-up).
std::string ExistingFile(const YamlValue& v, const fs::path& dir) {
  const std::string path = Resolve(dir, v.String());
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) v.Fail("no such file: '" + path + "'");
  return path;
}

// ExistingFile, or "" for an empty string (the key given as "" = none).
std::string ExistingFileOrEmpty(const YamlValue& v, const fs::path& dir) {
  return v.String().empty() ? std::string() : ExistingFile(v, dir);
}

std::string Source(const YamlValue& v, const fs::path& dir) {
  const std::string s = v.String();
  for (const char* scheme : {"rtsp://", "http://", "https://"})
    if (s.rfind(scheme, 0) == 0) return s;  // a URL, not a path
  if (s.rfind(kV4l2Prefix, 0) != 0) return Resolve(dir, s);
  if (s.size() <= 5 || s[5] != '/')
    v.Fail("a V4L2 source is v4l2:DEVICE with an absolute device path (v4l2:/dev/video0), got '" + s + "'");
  return s;
}

// A control key: a lower-case name as v4l2-ctl spells it, or a numeric id
// 0x... (normalised to 0x + 8 lower-case hex digits so that two spellings of
// one id merge).
std::string ControlKey(const YamlValue& v, const std::string& name) {
  if (name.size() > 2 && name[0] == '0' && (name[1] == 'x' || name[1] == 'X')) {
    std::uint32_t id = 0;
    const char* first = name.data() + 2;
    const char* last = name.data() + name.size();
    const auto [end, ec] = std::from_chars(first, last, id, 16);
    if (ec != std::errc() || end != last || id == 0)
      v.FailAtKey("a numeric control id is 0x followed by at most 8 hex digits (not 0), got '" + name + "'");
    char text[11];
    std::snprintf(text, sizeof(text), "0x%08x", id);
    return text;
  }
  const bool valid = !name.empty() && std::islower(static_cast<unsigned char>(name[0])) &&
                     std::all_of(name.begin(), name.end(), [](char c) {
                       return std::islower(static_cast<unsigned char>(c)) || std::isdigit(static_cast<unsigned char>(c)) ||
                              c == '_';
                     });
  if (!valid)
    v.FailAtKey("a control is a lower-case name as v4l2-ctl --list-ctrls prints it (exposure_time_absolute) or a "
                "numeric id (0x009a0902), got '" + name + "'");
  return name;
}

// Applies the keys present in `m` (the defaults or one camera entry) on top of
// *c: the deep merge, one key at a time. (Long: one flat block per schema
// section, in the schema's order, so that it reads as the schema.)
void Apply(const YamlMap& m, const fs::path& dir, CameraConfig* c) {
  if (const auto e = m.Get("scene")) c->scene = Resolve(dir, e->String());
  if (const auto e = m.Get("model")) c->model = Resolve(dir, e->String());
  if (const auto e = m.Get("source")) c->source = Source(*e, dir);
  if (const auto e = m.Get("credentials_file")) c->credentials_file = ExistingFileOrEmpty(*e, dir);
  if (const auto e = m.Get("fps")) c->fps = NonNegative(*e);
  if (const auto e = m.Get("realtime")) c->realtime = e->Boolean();
  if (const auto e = m.Get("loop")) c->loop = e->Boolean();
  if (const auto e = m.Get("v4l2")) {
    const YamlMap v(*e, {"width", "height", "format", "buffers", "timeout_s", "manual_exposure", "controls"});
    if (const auto x = v.Get("width")) c->v4l2.width = x->Int(1, 65536);
    if (const auto x = v.Get("height")) c->v4l2.height = x->Int(1, 65536);
    if (const auto x = v.Get("format")) c->v4l2.format = x->Enum({"auto", "GREY", "Y16", "YUYV", "MJPG"});
    if (const auto x = v.Get("buffers")) c->v4l2.buffers = x->Int(1, 32);
    if (const auto x = v.Get("timeout_s")) {
      const double timeout_ms = std::round(Positive(*x) * 1000);
      if (!(timeout_ms >= 1 && timeout_ms <= INT_MAX))
        x->Fail("must be in [0.001, 2147483] seconds (V4L2 waits whole milliseconds), got " + DescribeYaml(x->node));
      c->v4l2.timeout_ms = static_cast<int>(timeout_ms);
    }
    if (const auto x = v.Get("manual_exposure")) c->v4l2.manual_exposure = x->Boolean();
    if (const auto x = v.Get("controls")) {
      for (const auto& [name, value] : x->Entries()) {
        const std::string key = ControlKey(value, name);
        const long long number = value.Integer(LLONG_MIN, LLONG_MAX);
        auto it = std::find_if(c->v4l2.controls.begin(), c->v4l2.controls.end(),
                               [&](const V4l2Control& control) { return control.name == key; });
        if (it != c->v4l2.controls.end()) {
          it->value = number;
        } else {
          V4l2Control control;
          control.name = key;  // a numeric id keeps its 0x text as the name, for messages and DescribeConfig
          if (key.rfind("0x", 0) == 0) control.id = static_cast<std::uint32_t>(std::stoul(key, nullptr, 16));
          control.value = number;
          c->v4l2.controls.push_back(control);
        }
      }
    }
  }
  if (const auto e = m.Get("reconnect")) {
    const YamlMap r(*e, {"initial_s", "max_s"});
    if (const auto x = r.Get("initial_s")) c->v4l2.reconnect_initial_s = Positive(*x);
    if (const auto x = r.Get("max_s")) c->v4l2.reconnect_max_s = Positive(*x);
  }
  if (const auto e = m.Get("reference")) {
    const YamlMap r(*e, {"policy", "frames", "file", "time_constant_s", "lag_frames"});
    if (const auto x = r.Get("policy")) c->reference = ParseEnum(*x, kReferencePolicies);
    if (const auto x = r.Get("frames")) c->reference_frames = IntAtLeast(*x, 1);
    if (const auto x = r.Get("file")) c->reference_file = Resolve(dir, x->String());
    if (const auto x = r.Get("time_constant_s")) c->reference_time_constant_s = Positive(*x);
    if (const auto x = r.Get("lag_frames")) c->reference_lag_frames = IntAtLeast(*x, 1);
  }
  if (const auto e = m.Get("gain")) {
    const YamlMap g(*e, {"compensate", "rebaseline_fraction"});
    if (const auto x = g.Get("compensate")) c->gain_compensate = x->Boolean();
    if (const auto x = g.Get("rebaseline_fraction")) c->rebaseline_fraction = Positive(*x);
  }
  if (const auto e = m.Get("filter")) {
    const YamlMap f(*e, {"kind", "window", "process_noise"});
    if (const auto x = f.Get("kind")) c->filter.kind = ParseEnum(*x, kFilterKinds);
    if (const auto x = f.Get("window")) c->filter.window = static_cast<int>(IntegerAtLeast(*x, 1, 100000));
    if (const auto x = f.Get("process_noise")) c->filter.process_noise = Positive(*x);
  }
  if (const auto e = m.Get("detection")) {
    const YamlMap d(*e, {"false_alarm", "min_texels", "smoothing_deg", "coarse_smoothing_deg", "coarse_revealed",
                         "robust", "robust_sigma", "calibrate", "min_fit_samples", "max_below_bonferroni",
                         "null_guard_frames", "tail_factors", "empirical_null", "empirical_null_window"});
    if (const auto x = d.Get("false_alarm")) {
      c->detection.false_alarm = x->Number();
      if (!(c->detection.false_alarm > 0 && c->detection.false_alarm < 1))
        x->Fail("must be in (0, 1), got " + DescribeYaml(x->node));
    }
    if (const auto x = d.Get("min_texels")) c->detection.min_texels = IntAtLeast(*x, 1);
    if (const auto x = d.Get("robust")) c->robust = ParseEnum(*x, kRobustModes);
    if (const auto x = d.Get("robust_sigma")) c->robust_sigma = Positive(*x);
    if (const auto x = d.Get("calibrate")) c->calibrate = x->Boolean();
    if (const auto x = d.Get("tail_factors")) c->tail_factors = x->Boolean();
    if (const auto x = d.Get("min_fit_samples")) c->calibration.min_fit_samples = IntAtLeast(*x, 2);
    if (const auto x = d.Get("max_below_bonferroni")) c->calibration.max_below_bonferroni = NonNegative(*x);
    if (const auto x = d.Get("null_guard_frames")) c->null_guard_frames = IntAtLeast(*x, 0);
    if (const auto x = d.Get("empirical_null")) c->empirical_null.enabled = x->Boolean();
    if (const auto x = d.Get("empirical_null_window"))
      c->empirical_null.window = IntAtLeast(*x, c->empirical_null.min_maps);
    if (const auto x = d.Get("smoothing_deg")) {
      c->smoothing_deg = NonNegative(*x);
      if (c->smoothing_deg > 45) x->Fail("must be in [0, 45] degrees, got " + DescribeYaml(x->node));
    }
    if (const auto x = d.Get("coarse_revealed")) c->coarse_revealed = x->Boolean();
    const auto coarse = d.Get("coarse_smoothing_deg");
    if (coarse) {
      c->coarse_smoothing_deg = NonNegative(*coarse);
      if (c->coarse_smoothing_deg > 45) coarse->Fail("must be in [0, 45] degrees, got " + DescribeYaml(coarse->node));
    }
    if (c->coarse_smoothing_deg > 0 && !(c->coarse_smoothing_deg > c->smoothing_deg)) {
      const std::string why = fmt::format("detection.coarse_smoothing_deg ({:g}) must exceed detection.smoothing_deg "
                                          "({:g}), or be 0 (no coarse scale)",
                                          c->coarse_smoothing_deg, c->smoothing_deg);
      if (coarse) coarse->Fail(why);
      if (const auto x = d.Get("smoothing_deg")) x->Fail(why);
    }
  }
  if (const auto e = m.Get("unexplained")) {
    const YamlMap u(*e, {"enabled", "max_explained", "region_level", "min_region_pixels", "min_score", "min_frames"});
    UnexplainedOptions& o = c->unexplained;
    if (const auto x = u.Get("enabled")) o.enabled = x->Boolean();
    if (const auto x = u.Get("max_explained")) {
      o.max_explained = Positive(*x);
      if (o.max_explained > 1) x->Fail("must be in (0, 1], got " + DescribeYaml(x->node));
    }
    if (const auto x = u.Get("region_level")) o.region_level = Positive(*x);
    if (const auto x = u.Get("min_region_pixels")) o.min_region_pixels = IntAtLeast(*x, 1);
    if (const auto x = u.Get("min_score")) o.min_score = Positive(*x);
    if (const auto x = u.Get("min_frames")) o.min_frames = IntAtLeast(*x, 1);
  }
  if (const auto e = m.Get("near_field")) {
    const YamlMap u(*e, {"enabled", "height_m", "radius_m", "min_distance_m", "max_distance_m", "min_log_lr",
                         "min_amplitude", "max_amplitude", "environment", "environment_scale"});
    NearFieldConfig& o = c->near_field;
    if (const auto x = u.Get("enabled")) o.enabled = x->Boolean();
    if (const auto x = u.Get("height_m")) o.model.height_m = Positive(*x);
    if (const auto x = u.Get("radius_m")) o.model.radius_m = Positive(*x);
    if (const auto x = u.Get("min_distance_m")) o.model.min_distance_m = Positive(*x);
    if (const auto x = u.Get("max_distance_m")) o.model.max_distance_m = Positive(*x);
    if (const auto x = u.Get("min_log_lr")) o.min_log_lr = Positive(*x);
    if (const auto x = u.Get("min_amplitude")) o.model.min_amplitude = Positive(*x);
    if (const auto x = u.Get("max_amplitude")) o.model.max_amplitude = Positive(*x);
    if (const auto x = u.Get("environment")) o.environment = ExistingFile(*x, dir);
    if (const auto x = u.Get("environment_scale")) o.environment_scale = Positive(*x);
  }
  if (const auto e = m.Get("albedo")) {
    const YamlMap u(*e, {"refresh", "frames", "sample_every_s", "quiet_frames", "min_diversity", "every_s",
                         "iterations", "mean_albedo", "min_improvement"});
    AlbedoRefreshOptions& o = c->albedo;
    if (const auto x = u.Get("refresh")) o.refresh = x->Boolean();
    if (const auto x = u.Get("frames")) o.frames = IntAtLeast(*x, 2);
    if (const auto x = u.Get("sample_every_s")) o.sample_every_s = Positive(*x);
    if (const auto x = u.Get("quiet_frames")) o.quiet_frames = IntAtLeast(*x, 1);
    if (const auto x = u.Get("min_diversity")) {
      o.min_diversity = NonNegative(*x);
      if (o.min_diversity > 1) x->Fail("must be in [0, 1], got " + DescribeYaml(x->node));
    }
    if (const auto x = u.Get("every_s")) o.every_s = Positive(*x);
    if (const auto x = u.Get("iterations")) o.iterations = IntAtLeast(*x, 1);
    if (const auto x = u.Get("mean_albedo")) {
      o.mean_albedo = Positive(*x);
      if (o.mean_albedo > 1) x->Fail("must be in (0, 1], got " + DescribeYaml(x->node));
    }
    if (const auto x = u.Get("min_improvement")) {
      o.min_improvement = NonNegative(*x);
      if (o.min_improvement >= 1) x->Fail("must be in [0, 1), got " + DescribeYaml(x->node));
    }
  }
  if (const auto e = m.Get("noise")) {
    const YamlMap nm(*e, {"prior_frames", "forgetting", "clip_sigma", "refresh_every"});
    if (const auto x = nm.Get("prior_frames")) c->noise.prior_frames = NonNegative(*x);
    if (const auto x = nm.Get("forgetting")) {
      c->noise.forgetting = Positive(*x);
      if (c->noise.forgetting > 1) x->Fail("must be in (0, 1], got " + DescribeYaml(x->node));
    }
    if (const auto x = nm.Get("clip_sigma")) c->noise.clip_sigma = Positive(*x);
    if (const auto x = nm.Get("refresh_every")) c->noise_refresh_every = IntAtLeast(*x, 1);
  }
  if (const auto e = m.Get("regularization")) {
    const YamlMap r(*e, {"lambda_s", "lambda_r"});
    if (const auto x = r.Get("lambda_s")) c->lambda_s = NonNegative(*x);
    if (const auto x = r.Get("lambda_r")) c->lambda_r = NonNegative(*x);
    if (c->lambda_s == 0 && c->lambda_r == 0)
      e->FailAtKey("lambda_s and lambda_r are both 0: the system would be singular wherever A is");
  }
  if (const auto e = m.Get("events")) {
    const YamlMap ev(*e, {"min_frames", "event_gap", "gate_deg", "near_gate_m"});
    if (const auto x = ev.Get("near_gate_m")) c->events.near_gate_m = Positive(*x);
    if (const auto x = ev.Get("min_frames")) c->events.min_frames = IntAtLeast(*x, 1);
    // event_gap 0 would end every event on the frame it starts: refused here,
    // as the tracker refuses it, rather than at run time.
    if (const auto x = ev.Get("event_gap")) c->events.event_gap = IntAtLeast(*x, 1);
    if (const auto x = ev.Get("gate_deg")) {
      c->events.gate_deg = x->Number();
      if (!(c->events.gate_deg > 0 && c->events.gate_deg <= 180))
        x->Fail("must be in (0, 180] degrees, got " + DescribeYaml(x->node));
    }
  }
  if (const auto e = m.Get("maps")) {
    const YamlMap mp(*e, {"write", "every", "max_files", "max_bytes"});
    if (const auto x = mp.Get("write")) c->maps_write = ParseEnum(*x, kMapsWrites);
    if (const auto x = mp.Get("every")) c->maps_every = IntAtLeast(*x, 1);
    if (const auto x = mp.Get("max_files")) c->maps_max_files = static_cast<long>(IntegerAtLeast(*x, 1, LONG_MAX));
    if (const auto x = mp.Get("max_bytes")) c->maps_max_bytes = IntegerAtLeast(*x, 1, LLONG_MAX);
  }
  if (const auto e = m.Get("hooks")) {
    const YamlMap h(*e, {"on_start", "on_end", "on_camera_lost", "on_camera_found", "timeout_s"});
    if (const auto x = h.Get("on_start")) c->hook_on_start = x->Strings();
    if (const auto x = h.Get("on_end")) c->hook_on_end = x->Strings();
    if (const auto x = h.Get("on_camera_lost")) c->hook_on_camera_lost = x->Strings();
    if (const auto x = h.Get("on_camera_found")) c->hook_on_camera_found = x->Strings();
    if (const auto x = h.Get("timeout_s")) c->hook_timeout_s = Positive(*x);
  }
  if (const auto e = m.Get("status")) {
    const YamlMap s(*e, {"interval_s"});
    if (const auto x = s.Get("interval_s")) c->status_interval_s = Positive(*x);
  }
  if (const auto e = m.Get("queue")) {
    const YamlMap q(*e, {"max_frames"});
    if (const auto x = q.Get("max_frames")) c->queue_max_frames = IntAtLeast(*x, 1);
  }
  if (const auto e = m.Get("camera_moved")) {
    const YamlMap cm(*e, {"check_every", "threshold_px", "resume", "compensate"});
    if (const auto x = cm.Get("check_every")) c->moved_check_every = IntAtLeast(*x, 1);
    if (const auto x = cm.Get("threshold_px")) c->moved_threshold_px = Positive(*x);
    if (const auto x = cm.Get("resume")) c->moved_resume = x->Boolean();
    if (const auto x = cm.Get("compensate")) c->moved_compensate = x->Boolean();
  }
  if (const auto e = m.Get("mqtt")) {
    const YamlMap q(*e, {"publish_maps"});
    if (const auto x = q.Get("publish_maps")) c->mqtt_publish_maps = x->Boolean();
  }
}

// A string that may be empty ("" or no value at all).
std::string MaybeEmptyString(const YamlValue& v) {
  if (v.IsNull() || (v.node.IsScalar() && v.node.Scalar().empty())) return "";
  return v.String();
}


// The top-level `mqtt:` section.
MqttConfig ParseMqtt(const YamlValue& value, const fs::path& dir) {
  const YamlMap m(value, {"host", "port", "client_id", "username", "password_file", "tls", "topic_prefix", "qos",
                          "retain_state", "publish_maps", "discovery_prefix", "queue_max"});
  MqttConfig q;
  q.enabled = true;
  if (const auto x = m.Get("host")) q.host = x->String();
  if (const auto x = m.Get("port")) q.port = x->Int(1, 65535);
  if (const auto x = m.Get("client_id")) q.client_id = x->String();
  if (const auto x = m.Get("username")) q.username = x->String();
  if (const auto x = m.Get("password_file")) q.password_file = ExistingFile(*x, dir);
  if (!q.password_file.empty() && q.username.empty())
    m.Fail("password_file", "a password needs a username (give mqtt.username)");
  if (const auto x = m.Get("tls")) {
    const YamlMap t(*x, {"ca_file", "cert_file", "key_file"});
    q.tls_ca_file = ExistingFile(t.Require("ca_file"), dir);
    if (const auto f = t.Get("cert_file")) q.tls_cert_file = ExistingFile(*f, dir);
    if (const auto f = t.Get("key_file")) q.tls_key_file = ExistingFile(*f, dir);
    if (q.tls_cert_file.empty() != q.tls_key_file.empty())
      t.Fail(q.tls_cert_file.empty() ? "key_file" : "cert_file", "cert_file and key_file go together");
  }
  if (const auto x = m.Get("topic_prefix")) {
    q.topic_prefix = x->String();
    const bool bad = q.topic_prefix.find_first_of("+# \t") != std::string::npos || q.topic_prefix.front() == '/' ||
                     q.topic_prefix.back() == '/';
    if (bad) x->Fail("a topic prefix has no '+', '#' or spaces and no leading or trailing '/', got '" + q.topic_prefix + "'");
  }
  if (const auto x = m.Get("qos")) q.qos = x->Int(0, 2);
  if (const auto x = m.Get("retain_state")) q.retain_state = x->Boolean();
  if (const auto x = m.Get("publish_maps")) q.publish_maps = x->Boolean();
  if (const auto x = m.Get("discovery_prefix")) {
    q.discovery_prefix = MaybeEmptyString(*x);
    if (q.discovery_prefix.find_first_of("+# ") != std::string::npos)
      x->Fail("a discovery prefix has no '+', '#' or spaces, got '" + q.discovery_prefix + "'");
  }
  if (const auto x = m.Get("queue_max")) q.queue_max = IntAtLeast(*x, 1);
  return q;
}

// A `listen:` value HOST:PORT with a port in [0, 65535].
void ParseListen(const YamlValue& x, std::string* host, int* port_out) {
  const std::string text = x.String();
  const std::size_t colon = text.rfind(':');
  int port = -1;
  if (colon != std::string::npos && colon > 0) {
    const char* first = text.data() + colon + 1;
    const char* last = text.data() + text.size();
    const auto [end, ec] = std::from_chars(first, last, port);
    if (ec != std::errc() || end != last || first == last) port = -1;
  }
  if (port < 0 || port > 65535) x.Fail("expected HOST:PORT with a port in [0, 65535], got '" + text + "'");
  *host = text.substr(0, colon);
  *port_out = port;
}

// The top-level `metrics:` section: listen HOST:PORT.
MetricsConfig ParseMetrics(const YamlValue& value) {
  const YamlMap m(value, {"listen"});
  MetricsConfig c;
  c.enabled = true;
  if (const auto x = m.Get("listen")) ParseListen(*x, &c.host, &c.port);
  return c;
}

// The top-level `http:` section: listen HOST:PORT and the basic-auth password file.
HttpConfig ParseHttp(const YamlValue& value, const fs::path& dir) {
  const YamlMap m(value, {"listen", "password_file"});
  HttpConfig c;
  c.enabled = true;
  if (const auto x = m.Get("listen")) ParseListen(*x, &c.host, &c.port);
  if (const auto x = m.Get("password_file")) c.password_file = ExistingFileOrEmpty(*x, dir);
  return c;
}

// Checks that need the merged camera; problems are reported at the camera's entry.
void CheckMerged(const YamlValue& item, const CameraConfig& c) {
  auto fail = [&](const std::string& key, const std::string& detail) {
    throw ConfigError(item.file, item.line, item.Child(key), detail);
  };
  if (c.source.empty()) fail("source", "required key is missing (give it here or in defaults)");
  if (c.scene.empty() && c.model.empty())
    fail("scene", "give scene (a scene file) or model (a model file), or both, here or in defaults");
  if (c.albedo.refresh && c.scene.empty())
    fail("albedo.refresh", "needs `scene:` (the white-albedo scene whose model the refresh scales), here or in defaults");
  if (c.reference == ReferencePolicy::kFile && c.reference_file.empty())
    fail("reference.file", "required by reference.policy 'file' (give it here or in defaults)");
  if (c.v4l2.reconnect_max_s < c.v4l2.reconnect_initial_s)
    fail("reconnect.max_s", "must be >= reconnect.initial_s (" + std::to_string(c.v4l2.reconnect_initial_s) +
                                "), got " + std::to_string(c.v4l2.reconnect_max_s));
  // The option structs' own checks, as the estimator and V4L2 capture run
  // them at start-up. The key is the section plus the first word of the
  // message (each Check() names its field first).
  auto check = [&](const char* section, const std::vector<std::string>& errors) {
    if (errors.empty()) return;
    const std::string& first = errors.front();
    const std::string field = first.substr(0, first.find(' '));
    // V4l2Options fields that the file spells elsewhere.
    const std::string key = field == "fps"                   ? "fps"
                            : field == "device"              ? "source"
                            : field == "timeout_ms"          ? "v4l2.timeout_s"
                            : field == "reconnect_initial_s" ? "reconnect.initial_s"
                            : field == "reconnect_max_s"     ? "reconnect.max_s"
                                                             : std::string(section) + "." + field;
    fail(key, first);
  };
  check("filter", c.filter.Check());
  check("detection", c.detection.Check());
  check("events", c.events.Check());
  check("noise", c.noise.Check());
  check("detection", c.calibration.Check());
  check("unexplained", c.unexplained.Check());
  check("near_field", c.near_field.Check());
  check("albedo", c.albedo.Check());
  if (c.is_v4l2()) check("v4l2", c.v4l2_options().Check());
}

bool ValidCameraName(const std::string& name) {
  return !name.empty() && std::all_of(name.begin(), name.end(), [](char ch) {
    return std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == '-';
  });
}

std::string DefaultStateDir() {
  // systemd's StateDirectory= sets $STATE_DIRECTORY (colon-separated when it lists several).
  if (const char* env = std::getenv("STATE_DIRECTORY"); env && *env) {
    const std::string first = std::string(env).substr(0, std::string(env).find(':'));
    if (!first.empty()) return fs::absolute(first).lexically_normal().string();
  }
  return fs::absolute("umbrad-state").lexically_normal().string();
}

// The shortest text that reads back as the same double.
std::string NumberText(double x) {
  char text[64];
  const auto [end, ec] = std::to_chars(text, text + sizeof(text), x);
  return ec == std::errc() ? std::string(text, end) : std::to_string(x);
}

}  // namespace

DaemonConfig LoadDaemonConfig(const std::string& path) {
  const YamlDocument doc = LoadYamlDocument(path, "configuration file");
  if (doc.empty()) throw ConfigError(path, 1, "", "the configuration file is empty (it needs at least cameras:)");
  const fs::path dir = fs::absolute(path).parent_path();
  const YamlMap top(doc.Root(), {"state_dir", "log_level", "defaults", "cameras", "mqtt", "metrics", "http"});

  DaemonConfig config;
  config.file = path;
  config.state_dir = top.Has("state_dir") ? Resolve(dir, top.Require("state_dir").String()) : DefaultStateDir();
  if (const auto e = top.Get("log_level")) config.log_level = ParseEnum(*e, kLogLevels);

  if (const auto e = top.Get("mqtt")) config.mqtt = ParseMqtt(*e, dir);
  if (const auto e = top.Get("metrics")) config.metrics = ParseMetrics(*e);
  if (const auto e = top.Get("http")) config.http = ParseHttp(*e, dir);
  // A camera's mqtt: overrides the top-level section, which must be there.
  auto check_mqtt = [&](const YamlMap& m) {
    if (m.Has("mqtt") && !config.mqtt.enabled)
      m.Fail("mqtt", "needs the top-level mqtt: section (the broker to publish to)");
  };

  CameraConfig defaults;
  defaults.mqtt_publish_maps = config.mqtt.publish_maps;
  if (const auto e = top.Get("defaults")) {
    const YamlMap m(*e, kCameraKeys);
    check_mqtt(m);
    Apply(m, dir, &defaults);
  }

  std::vector<std::string> camera_keys = {"name"};
  camera_keys.insert(camera_keys.end(), kCameraKeys.begin(), kCameraKeys.end());
  const YamlValue cameras = top.Require("cameras");
  const std::vector<YamlValue> items = cameras.Elements();
  if (items.empty()) cameras.Fail("at least one camera is needed");
  std::vector<int> name_lines;
  for (const YamlValue& item : items) {
    const YamlMap m(item, camera_keys);
    check_mqtt(m);
    const YamlValue name_value = m.Require("name");
    CameraConfig camera = defaults;
    camera.name = name_value.String();
    if (!ValidCameraName(camera.name))
      name_value.Fail("a camera name is letters, digits, '_' and '-' (it names a directory), got '" + camera.name +
                      "'");
    for (std::size_t i = 0; i < config.cameras.size(); ++i)
      if (config.cameras[i].name == camera.name)
        name_value.Fail("duplicate camera name '" + camera.name + "' (also cameras[" + std::to_string(i) + "], line " +
                        std::to_string(name_lines[i]) + ")");
    Apply(m, dir, &camera);
    camera.calibration.false_alarm = camera.detection.false_alarm;  // one rate, two consumers
    CheckMerged(item, camera);
    if (camera.is_v4l2())
      for (std::size_t i = 0; i < config.cameras.size(); ++i)
        if (config.cameras[i].source == camera.source)
          throw ConfigError(path, item.line, item.Child("source"),
                            "the device " + camera.v4l2_path() + " is already cameras[" + std::to_string(i) +
                                "] ('" + config.cameras[i].name + "'); a device can serve one camera only");
    camera.state_dir = (fs::path(config.state_dir) / camera.name).string();
    config.cameras.push_back(std::move(camera));
    name_lines.push_back(name_value.line);
  }
  return config;
}

namespace {

// The mqtt: and metrics: sections for DescribeConfig, when configured (the password file's path only).
void DescribeMonitoring(const DaemonConfig& config, YAML::Emitter& out) {
  auto key = [&](const char* name) -> YAML::Emitter& { return out << YAML::Key << name << YAML::Value; };
  auto integer = [&](const char* name, long long x) { key(name) << std::to_string(x); };
  auto boolean = [&](const char* name, bool x) { key(name) << (x ? "true" : "false"); };
  if (config.mqtt.enabled) {
    const MqttConfig& q = config.mqtt;
    key("mqtt") << YAML::BeginMap;
    key("host") << q.host;
    integer("port", q.port);
    key("client_id") << q.client_id;
    if (!q.username.empty()) key("username") << q.username;
    if (!q.password_file.empty()) key("password_file") << q.password_file;  // the path only, never the password
    if (!q.tls_ca_file.empty()) {
      key("tls") << YAML::BeginMap;
      key("ca_file") << q.tls_ca_file;
      if (!q.tls_cert_file.empty()) key("cert_file") << q.tls_cert_file;
      if (!q.tls_key_file.empty()) key("key_file") << q.tls_key_file;
      out << YAML::EndMap;
    }
    key("topic_prefix") << q.topic_prefix;
    integer("qos", q.qos);
    boolean("retain_state", q.retain_state);
    boolean("publish_maps", q.publish_maps);
    key("discovery_prefix") << YAML::DoubleQuoted << q.discovery_prefix;
    integer("queue_max", q.queue_max);
    out << YAML::EndMap;
  }
  if (config.metrics.enabled) {
    key("metrics") << YAML::Flow << YAML::BeginMap;
    key("listen") << (config.metrics.host + ":" + std::to_string(config.metrics.port));
    out << YAML::EndMap;
  }
  if (config.http.enabled) {
    key("http") << YAML::Flow << YAML::BeginMap;
    key("listen") << (config.http.host + ":" + std::to_string(config.http.port));
    key("password_file") << YAML::DoubleQuoted << config.http.password_file;
    out << YAML::EndMap;
  }
}

}  // namespace

std::string DescribeConfig(const DaemonConfig& config) {
  YAML::Emitter out;
  auto key = [&](const char* name) -> YAML::Emitter& { return out << YAML::Key << name << YAML::Value; };
  auto number = [&](const char* name, double x) { key(name) << NumberText(x); };
  auto integer = [&](const char* name, long long x) { key(name) << std::to_string(x); };
  auto boolean = [&](const char* name, bool x) { key(name) << (x ? "true" : "false"); };
  auto argv = [&](const char* name, const std::vector<std::string>& args) {
    key(name) << YAML::Flow << YAML::BeginSeq;
    for (const std::string& a : args) out << YAML::DoubleQuoted << a;
    out << YAML::EndSeq;
  };

  out << YAML::Comment("umbrad effective configuration" +
                       (config.file.empty() ? std::string() : " (from " + config.file + ")"))
      << YAML::Newline;
  out << YAML::BeginMap;
  key("state_dir") << config.state_dir;
  key("log_level") << LogLevelName(config.log_level);
  key("cameras") << YAML::BeginSeq;
  for (const CameraConfig& c : config.cameras) {
    out << YAML::BeginMap;
    key("name") << c.name;
    if (!c.scene.empty()) key("scene") << c.scene;
    if (!c.model.empty()) key("model") << c.model;
    key("source") << c.source;
    if (!c.credentials_file.empty()) key("credentials_file") << c.credentials_file;
    number("fps", c.fps);
    boolean("realtime", c.realtime);
    boolean("loop", c.loop);
    key("v4l2") << YAML::BeginMap;
    integer("width", c.v4l2.width);
    integer("height", c.v4l2.height);
    key("format") << YAML::DoubleQuoted << c.v4l2.format;  // quoted: a FourCC such as "Y16 " keeps its space
    integer("buffers", c.v4l2.buffers);
    number("timeout_s", c.v4l2.timeout_ms / 1000.0);
    boolean("manual_exposure", c.v4l2.manual_exposure);
    key("controls") << YAML::Flow << YAML::BeginMap;
    for (const V4l2Control& control : c.v4l2.controls)
      out << YAML::Key << control.name << YAML::Value << std::to_string(control.value);
    out << YAML::EndMap << YAML::EndMap;
    key("reconnect") << YAML::Flow << YAML::BeginMap;
    number("initial_s", c.v4l2.reconnect_initial_s);
    number("max_s", c.v4l2.reconnect_max_s);
    out << YAML::EndMap;
    key("reference") << YAML::BeginMap;
    key("policy") << ReferencePolicyName(c.reference);
    integer("frames", c.reference_frames);
    if (!c.reference_file.empty()) key("file") << c.reference_file;
    number("time_constant_s", c.reference_time_constant_s);
    integer("lag_frames", c.reference_lag_frames);
    out << YAML::EndMap;
    key("gain") << YAML::Flow << YAML::BeginMap;
    boolean("compensate", c.gain_compensate);
    number("rebaseline_fraction", c.rebaseline_fraction);
    out << YAML::EndMap;
    key("filter") << YAML::Flow << YAML::BeginMap;
    key("kind") << FilterKindName(c.filter.kind);
    integer("window", c.filter.window);
    number("process_noise", c.filter.process_noise);
    out << YAML::EndMap;
    key("detection") << YAML::Flow << YAML::BeginMap;
    number("false_alarm", c.detection.false_alarm);
    integer("min_texels", c.detection.min_texels);
    number("smoothing_deg", c.smoothing_deg);
    number("coarse_smoothing_deg", c.coarse_smoothing_deg);
    boolean("coarse_revealed", c.coarse_revealed);
    key("robust") << RobustModeName(c.robust);
    number("robust_sigma", c.robust_sigma);
    boolean("calibrate", c.calibrate);
    boolean("tail_factors", c.tail_factors);
    integer("min_fit_samples", c.calibration.min_fit_samples);
    number("max_below_bonferroni", c.calibration.max_below_bonferroni);
    integer("null_guard_frames", c.null_guard_frames);
    boolean("empirical_null", c.empirical_null.enabled);
    integer("empirical_null_window", c.empirical_null.window);
    out << YAML::EndMap;
    key("unexplained") << YAML::Flow << YAML::BeginMap;
    boolean("enabled", c.unexplained.enabled);
    number("max_explained", c.unexplained.max_explained);
    number("region_level", c.unexplained.region_level);
    integer("min_region_pixels", c.unexplained.min_region_pixels);
    number("min_score", c.unexplained.min_score);
    integer("min_frames", c.unexplained.min_frames);
    out << YAML::EndMap;
    key("near_field") << YAML::Flow << YAML::BeginMap;
    boolean("enabled", c.near_field.enabled);
    number("height_m", c.near_field.model.height_m);
    number("radius_m", c.near_field.model.radius_m);
    number("min_distance_m", c.near_field.model.min_distance_m);
    number("max_distance_m", c.near_field.model.max_distance_m);
    number("min_log_lr", c.near_field.min_log_lr);
    number("min_amplitude", c.near_field.model.min_amplitude);
    number("max_amplitude", c.near_field.model.max_amplitude);
    if (!c.near_field.environment.empty()) key("environment") << c.near_field.environment;
    number("environment_scale", c.near_field.environment_scale);
    out << YAML::EndMap;
    key("albedo") << YAML::Flow << YAML::BeginMap;
    boolean("refresh", c.albedo.refresh);
    integer("frames", c.albedo.frames);
    number("sample_every_s", c.albedo.sample_every_s);
    integer("quiet_frames", c.albedo.quiet_frames);
    number("min_diversity", c.albedo.min_diversity);
    number("every_s", c.albedo.every_s);
    integer("iterations", c.albedo.iterations);
    number("mean_albedo", c.albedo.mean_albedo);
    number("min_improvement", c.albedo.min_improvement);
    out << YAML::EndMap;
    key("noise") << YAML::Flow << YAML::BeginMap;
    number("prior_frames", c.noise.prior_frames);
    number("forgetting", c.noise.forgetting);
    number("clip_sigma", c.noise.clip_sigma);
    integer("refresh_every", c.noise_refresh_every);
    out << YAML::EndMap;
    key("regularization") << YAML::Flow << YAML::BeginMap;
    number("lambda_s", c.lambda_s);
    number("lambda_r", c.lambda_r);
    out << YAML::EndMap;
    key("events") << YAML::Flow << YAML::BeginMap;
    integer("min_frames", c.events.min_frames);
    integer("event_gap", c.events.event_gap);
    number("gate_deg", c.events.gate_deg);
    number("near_gate_m", c.events.near_gate_m);
    out << YAML::EndMap;
    key("maps") << YAML::Flow << YAML::BeginMap;
    key("write") << MapsWriteName(c.maps_write);
    integer("every", c.maps_every);
    integer("max_files", c.maps_max_files);
    integer("max_bytes", c.maps_max_bytes);
    out << YAML::EndMap;
    key("hooks") << YAML::BeginMap;
    argv("on_start", c.hook_on_start);
    argv("on_end", c.hook_on_end);
    argv("on_camera_lost", c.hook_on_camera_lost);
    argv("on_camera_found", c.hook_on_camera_found);
    number("timeout_s", c.hook_timeout_s);
    out << YAML::EndMap;
    key("status") << YAML::Flow << YAML::BeginMap;
    number("interval_s", c.status_interval_s);
    out << YAML::EndMap;
    key("queue") << YAML::Flow << YAML::BeginMap;
    integer("max_frames", c.queue_max_frames);
    out << YAML::EndMap;
    key("camera_moved") << YAML::Flow << YAML::BeginMap;
    integer("check_every", c.moved_check_every);
    number("threshold_px", c.moved_threshold_px);
    boolean("resume", c.moved_resume);
    boolean("compensate", c.moved_compensate);
    out << YAML::EndMap;
    if (config.mqtt.enabled) {
      key("mqtt") << YAML::Flow << YAML::BeginMap;
      boolean("publish_maps", c.mqtt_publish_maps);
      out << YAML::EndMap;
    }
    out << YAML::EndMap;
  }
  out << YAML::EndSeq;
  DescribeMonitoring(config, out);
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

DaemonConfig ConfigForReplay(const std::string& scene_or_model, const std::string& source) {
  if (scene_or_model.empty()) throw std::invalid_argument("ConfigForReplay: no scene or model given");
  if (source.empty()) throw std::invalid_argument("ConfigForReplay: no source given");
  DaemonConfig config;
  config.state_dir = DefaultStateDir();
  CameraConfig camera;
  camera.name = "replay";
  std::string ext = fs::path(scene_or_model).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char ch) { return std::tolower(ch); });
  const std::string path = fs::absolute(scene_or_model).lexically_normal().string();
  if (ext == ".yaml" || ext == ".yml") {
    camera.scene = path;
  } else {
    camera.model = path;
  }
  camera.source = source.rfind(kV4l2Prefix, 0) == 0 ? source : fs::absolute(source).lexically_normal().string();
  camera.state_dir = (fs::path(config.state_dir) / camera.name).string();
  config.cameras.push_back(std::move(camera));
  return config;
}

}  // namespace umbra
