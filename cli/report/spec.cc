// The spec loader: every key checked through io/strict_yaml.h, so a typo or
// a wrong type is a ConfigError naming FILE:LINE: KEY rather than a default.
#include "cli/report/spec.h"

#include <climits>
#include <filesystem>

#include "io/config_error.h"
#include "io/strict_yaml.h"

namespace umbra {

namespace fs = std::filesystem;

std::vector<SolverOptions> ReportSpec::SolverSettings() const {
  std::vector<SolverOptions> out;
  for (const ReportSolverEntry& e : solvers) {
    SolverOptions o;
    o.kind = e.kind;
    o.warm_start = e.warm_start;
    if (e.kind == SolverKind::kLowRank) {
      for (int k : e.ranks) {
        o.rank = k;
        out.push_back(o);
      }
    } else if (e.kind == SolverKind::kConjugateGradient || e.kind == SolverKind::kGradientDescent) {
      for (int it : e.iterations) {
        o.max_iterations = it;
        out.push_back(o);
      }
    } else {
      out.push_back(o);
    }
  }
  return out;
}

namespace {

// A noise level; `seed` (null = the key is refused) for the sensor entry.
void ReadNoise(const YamlValue& v, NoiseLevel* level, std::uint64_t* seed) {
  const YamlMap m(v, seed ? std::vector<std::string>{"photons_per_unit", "read_noise", "seed"}
                          : std::vector<std::string>{"photons_per_unit", "read_noise"});
  if (const auto e = m.Get("photons_per_unit")) {
    level->photons_per_unit = e->Number();
    if (level->photons_per_unit < 0) e->Fail("must be >= 0 (0 = no shot noise)");
  }
  if (const auto e = m.Get("read_noise")) {
    level->read_noise = e->Number();
    if (level->read_noise < 0) e->Fail("must be >= 0");
  }
  if (seed)
    if (const auto e = m.Get("seed")) *seed = static_cast<std::uint64_t>(e->Integer(0, LLONG_MAX));
}

// The solver entries, each checked for the keys its kind takes.
std::vector<ReportSolverEntry> ReadSolvers(const YamlValue& solvers) {
  std::vector<std::string> kinds;
  for (SolverKind k : {SolverKind::kCholesky, SolverKind::kCholeskyNoCheck, SolverKind::kCholeskyDouble,
                       SolverKind::kCholeskyFloat, SolverKind::kDenseOperator, SolverKind::kDenseFloat,
                       SolverKind::kLowRank, SolverKind::kConjugateGradient,
                       SolverKind::kGradientDescent, SolverKind::kRefactor})
    kinds.push_back(SolverKindName(k));
  std::vector<ReportSolverEntry> out;
  for (const YamlValue& item : solvers.Elements()) {
    const YamlMap m(item, {"kind", "ranks", "iterations", "warm_start"});
    ReportSolverEntry entry;
    ParseSolverKind(m.Require("kind").Enum(kinds), &entry.kind);
    auto positive_ints = [](const YamlValue& v) {
      std::vector<int> values;
      for (const YamlValue& x : v.Elements()) values.push_back(x.Int(1, 1 << 20));
      if (values.empty()) v.Fail("expected a non-empty list of positive integers");
      return values;
    };
    const bool needs_ranks = entry.kind == SolverKind::kLowRank;
    const bool needs_caps = entry.kind == SolverKind::kConjugateGradient || entry.kind == SolverKind::kGradientDescent;
    if (const auto e = m.Get("ranks")) {
      if (!needs_ranks) e->FailAtKey("only the lowrank solver takes ranks");
      entry.ranks = positive_ints(*e);
    } else if (needs_ranks) {
      m.Fail("ranks", "required key is missing (the lowrank solver needs a list of ranks)");
    }
    if (const auto e = m.Get("iterations")) {
      if (!needs_caps) e->FailAtKey("only the cg and gd solvers take iterations");
      entry.iterations = positive_ints(*e);
    } else if (needs_caps) {
      m.Fail("iterations", "required key is missing (cg and gd need a list of iteration caps)");
    }
    if (const auto e = m.Get("warm_start")) {
      if (entry.kind != SolverKind::kConjugateGradient) e->FailAtKey("only the cg solver takes warm_start");
      entry.warm_start = e->Boolean();
    }
    out.push_back(std::move(entry));
  }
  return out;
}

}  // namespace

ReportSpec LoadReportSpec(const std::string& path) {
  const YamlDocument doc = LoadYamlDocument(path, "report spec");
  if (doc.empty()) throw ConfigError(path, 1, "", "empty report spec: it needs recording, scene, model_cache, solvers");
  ReportSpec spec;
  spec.file = path;
  const YamlMap top(doc.Root(), {"recording", "scene", "model_cache", "hdri", "reference_frame", "sensor", "solvers",
                                 "timing", "batch_sizes", "lambda_sweep", "absolute", "snr_sweep", "resolution_sweep",
                                 "samples_sweep", "peer"});
  const fs::path dir = fs::path(path).parent_path();
  auto resolve = [&](const std::string& p) {
    return fs::path(p).is_absolute() ? p : (dir / p).lexically_normal().string();
  };
  spec.recording = resolve(top.Require("recording").String());
  spec.scene = resolve(top.Require("scene").String());
  spec.model_cache = resolve(top.Require("model_cache").String());
  if (const auto e = top.Get("hdri")) spec.hdri = resolve(e->String());
  if (const auto e = top.Get("reference_frame")) spec.reference_frame = e->Int(0, 1000000);
  if (const auto e = top.Get("sensor")) ReadNoise(*e, &spec.sensor, &spec.sensor_seed);
  const YamlValue solvers = top.Require("solvers");
  spec.solvers = ReadSolvers(solvers);
  if (spec.solvers.empty()) solvers.Fail("expected a non-empty list of solvers");
  if (const auto e = top.Get("timing")) {
    const YamlMap m(*e, {"min_samples", "seconds_per_solver"});
    if (const auto v = m.Get("min_samples")) spec.min_samples = v->Int(1, 100000);
    if (const auto v = m.Get("seconds_per_solver")) {
      spec.seconds_per_solver = v->Number();
      if (!(spec.seconds_per_solver > 0)) v->Fail("must be > 0");
    }
  }
  if (const auto e = top.Get("batch_sizes")) {
    spec.batch_sizes.clear();
    for (const YamlValue& v : e->Elements()) spec.batch_sizes.push_back(v.Int(1, 4096));
  }
  if (const auto e = top.Get("lambda_sweep")) {
    const YamlMap m(*e, {"lambda_s", "lambda_r", "compare_solvers"});
    m.RequireKeys({"lambda_s", "lambda_r"});
    auto list = [](const YamlValue& v, bool positive) {
      std::vector<double> out = v.Numbers();
      if (out.empty()) v.Fail("expected a non-empty list of numbers");
      for (double x : out)
        if (positive ? !(x > 0) : !(x >= 0)) v.Fail(positive ? "every value must be > 0" : "every value must be >= 0");
      return out;
    };
    spec.lambda_s = list(m.Require("lambda_s"), false);
    spec.lambda_r = list(m.Require("lambda_r"), true);
    if (const auto v = m.Get("compare_solvers")) spec.lambda_compare_solvers = v->Boolean();
  }
  if (const auto e = top.Get("absolute")) {
    const YamlMap m(*e, {"max_iterations", "tolerance"});
    if (const auto v = m.Get("max_iterations")) spec.absolute_max_iterations = v->Int(1, 1000000);
    if (const auto v = m.Get("tolerance")) {
      spec.absolute_tolerance = v->Number();
      if (!(spec.absolute_tolerance >= 1e-12 && spec.absolute_tolerance < 1)) v->Fail("must be in [1e-12, 1)");
    }
  }
  if (const auto e = top.Get("snr_sweep"))
    for (const YamlValue& v : e->Elements()) {
      NoiseLevel level;
      ReadNoise(v, &level, nullptr);
      spec.snr_sweep.push_back(level);
    }
  for (const char* key : {"resolution_sweep", "samples_sweep"})
    if (const auto e = top.Get(key)) {
      auto& out = std::string(key) == "resolution_sweep" ? spec.resolution_sweep : spec.samples_sweep;
      for (const YamlValue& v : e->Elements()) {
        out.push_back(resolve(v.String()));
        if (!fs::exists(out.back())) v.Fail("no such scene file '" + out.back() + "'");
      }
    }
  if (const auto e = top.Get("peer")) {
    const YamlMap m(*e, {"python", "script", "lstsq_frames", "repeats", "reference_ms"});
    spec.python = m.Has("python") ? m.Require("python").String() : "/usr/bin/python3";
    spec.peer_script = resolve(m.Require("script").String());
    if (!fs::exists(spec.peer_script)) m.Fail("script", "no such file '" + spec.peer_script + "'");
    if (const auto v = m.Get("lstsq_frames")) spec.peer_lstsq_frames = v->Int(0, 1000);
    if (const auto v = m.Get("repeats")) spec.peer_repeats = v->Int(1, 1000);
    if (const auto v = m.Get("reference_ms")) {
      spec.peer_reference_ms = v->Number();
      if (!(spec.peer_reference_ms > 0)) v->Fail("must be > 0 (milliseconds per frame)");
    }
  }
  if (!fs::exists(spec.scene)) top.Fail("scene", "no such scene file '" + spec.scene + "'");
  if (!spec.hdri.empty() && !fs::exists(spec.hdri))
    top.Fail("hdri", "no such file '" + spec.hdri + "' (run scripts/setup.sh to convert the HDRIs)");
  return spec;
}

}  // namespace umbra
