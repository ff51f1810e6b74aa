// Why the measurements are taken the way they are lives next to each step:
// warm-ups, the timing loop's budget and the truth's resampling.
#include "cli/report/runs.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <stdexcept>

#include <spdlog/fmt/fmt.h>
#include <yaml-cpp/yaml.h>

#include "cli/progress_printer.h"
#include "estimator/conventions.h"
#include "estimator/metrics.h"
#include "estimator/sensor.h"
#include "estimator/transport.h"
#include "io/image_io.h"
#include "io/model_file.h"
#include "io/model_images.h"
#include "io/recording.h"

namespace umbra::report {
namespace {

namespace fs = std::filesystem;

// A truth map (RGB or Y, at the recording's env resolution) as the model's
// luminance on its grid: exact solid-angle averages over nested texels.
// ResampleEquirect is not used: it clamps negatives, and differential maps are negative.
Eigen::VectorXd TruthOnGrid(const EnvImage& truth, const EnvGrid& grid, const std::string& what) {
  if (truth.height % grid.height != 0 || truth.width % grid.width != 0 ||
      truth.height / grid.height != truth.width / grid.width)
    throw std::runtime_error(fmt::format(
        "{}: the model's env is {}x{} but the truth maps are {}x{}: a sweep model's env must divide the truth's "
        "(render the frames with a finer scene for finer models)",
        what, grid.height, grid.width, truth.height, truth.width));
  const int f = truth.height / grid.height;
  const EnvGrid fine{truth.height, truth.width};
  Eigen::VectorXd out(grid.size());
  for (int r = 0; r < grid.height; ++r)
    for (int c = 0; c < grid.width; ++c) {
      double sum = 0, weight = 0;
      for (int a = 0; a < f; ++a)
        for (int b = 0; b < f; ++b) {
          const int rr = r * f + a, cc = c * f + b;
          double v = 0;
          if (truth.channels == 3)
            v = Luminance<double>(truth.at(rr, cc, 0), truth.at(rr, cc, 1), truth.at(rr, cc, 2));
          else
            v = truth.at(rr, cc, 0);
          sum += v * fine.SolidAngle(rr);
          weight += fine.SolidAngle(rr);
        }
      out[grid.Index(r, c)] = sum / weight;
    }
  return out;
}

// Gaussian smoothing (sigma 1 texel, 5x5 support, wrapping in azimuth,
// weights renormalised over kept texels), for finding lobes rather than
// single noisy texels.
Eigen::VectorXd Smoothed(const EnvGrid& g, const Eigen::VectorXd& full, const std::vector<std::uint8_t>& mask) {
  Eigen::VectorXd out = Eigen::VectorXd::Zero(g.size());
  for (int r = 0; r < g.height; ++r)
    for (int c = 0; c < g.width; ++c) {
      if (!mask[g.Index(r, c)]) continue;
      double sum = 0, weight = 0;
      for (int a = -2; a <= 2; ++a)
        for (int b = -2; b <= 2; ++b) {
          const int rr = r + a;
          if (rr < 0 || rr >= g.height) continue;
          const int cc = ((c + b) % g.width + g.width) % g.width;
          if (!mask[g.Index(rr, cc)]) continue;
          const double w = std::exp(-(a * a + b * b) / 2.0);
          sum += w * full[g.Index(rr, cc)];
          weight += w;
        }
      out[g.Index(r, c)] = sum / weight;
    }
  return out;
}

std::string CpuModel() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) return line.substr(line.find_first_not_of(" \t", colon + 1));
    }
  return "unknown";
}

std::string CachePathFor(const ReportSpec& spec, const std::string& scene) {
  const fs::path p(scene);
  return (fs::path(spec.model_cache) / (p.parent_path().filename().string() + "_" + p.stem().string() + ".model"))
      .string();
}

}  // namespace

std::shared_ptr<spdlog::logger> Log() {
  auto logger = spdlog::get("cli");
  return logger ? logger : spdlog::default_logger();
}

double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const auto rank = static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size())));
  return v[std::clamp<std::size_t>(rank, 1, v.size()) - 1];
}

double Median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double Mean(const std::vector<double>& v) {
  return v.empty() ? NAN : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

double RelDiff(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a - b).norm() / std::max(b.norm(), 1e-300);
}

Recording LoadRecording(const ReportSpec& spec) {
  const fs::path yaml = fs::path(spec.recording) / "recording.yaml";
  if (!fs::exists(yaml))
    throw std::runtime_error(fmt::format("{}: recording: '{}' has no recording.yaml; render the test set with "
                                         "`bash scripts/make_report_frames.sh`",
                                         spec.file, spec.recording));
  RecordingReader reader = RecordingReader::Open(spec.recording);
  const RecordingInfo& info = reader.info();
  if (info.ground_truth.diff_pattern.empty())
    throw std::runtime_error(fmt::format("{}: ground_truth.diff_pattern is missing: the report needs the true "
                                         "differential maps (a distant_occluder sequence)",
                                         yaml.string()));
  Recording rec;
  rec.path = spec.recording;
  if (!info.generator_yaml.empty()) {
    const YAML::Node g = YAML::Load(info.generator_yaml);
    if (!g["exposure"])
      throw std::runtime_error(yaml.string() + ": generator.exposure is missing: the truth's scale is unknown");
    rec.exposure = g["exposure"].as<double>();
    if (g["rotation_deg"]) rec.rotation_deg = g["rotation_deg"].as<double>();
    if (g["env"]) rec.env = g["env"].as<std::string>();
    if (g["command"]) rec.generator_command = g["command"].as<std::string>();
  }
  Frame frame;
  while (reader.Next(&frame)) {
    rec.linear = frame.is_linear_float;
    rec.frames.push_back(frame.image.clone());
    const int i = frame.index;
    rec.truth.push_back(ReadExr((fs::path(info.directory) / FormatFramePattern(info.ground_truth.diff_pattern, i)).string()));
    bool has = false;
    Eigen::Vector3d dir = Eigen::Vector3d::UnitX();
    if (!info.ground_truth.per_frame.empty()) {
      const fs::path p = fs::path(info.directory) / FormatFramePattern(info.ground_truth.per_frame, i);
      const YAML::Node n = YAML::LoadFile(p.string());
      const YAML::Node o = n["occluder"];
      if (o && !o.IsNull()) {
        const double az = o["azimuth_deg"].as<double>();
        const double el = o["elevation_centre_deg"] ? o["elevation_centre_deg"].as<double>()
                                                    : o["elevation_deg"].as<double>();
        dir = AnglesToDirection((90 - el) * kPi / 180, az * kPi / 180);
        has = true;
      }
    }
    rec.has_occluder.push_back(has);
    rec.occluder_direction.push_back(dir);
  }
  if (spec.reference_frame >= static_cast<int>(rec.frames.size()))
    throw std::runtime_error(fmt::format("{}: reference_frame: {} but the recording has {} frames", spec.file,
                                         spec.reference_frame, rec.frames.size()));
  if (rec.frames.size() < 2) throw std::runtime_error(yaml.string() + ": the report needs at least 2 frames");
  return rec;
}

TestSet MakeTestSet(const Model& model, const Recording& rec, const ReportSpec& spec, const NoiseLevel& noise,
                    std::uint64_t seed, const std::string& scene_path) {
  const Transport& t = model.transport;
  if (!model.input.mono)
    throw std::runtime_error(scene_path + ": the report measures one-channel (input.mono: true) models");
  TestSet set;
  const int frames = static_cast<int>(rec.frames.size());
  set.y.resize(model.kept_pixels(), frames);
  std::vector<std::uint8_t> valid_all(model.kept_pixels(), 1);
  Scene scene;
  scene.camera = model.camera;
  for (int i = 0; i < frames; ++i) {
    cv::Mat image = rec.frames[i];
    const bool add_noise = rec.linear && (noise.photons_per_unit > 0 || noise.read_noise > 0);
    if (add_noise) {
      // The sensor model of `umbra render` (estimator/sensor.h) on the
      // noise-free linear render: exposure already applied, no clipping
      // beyond the renderer's, linear float out.
      const int w = image.cols, h = image.rows, c = image.channels();
      CameraModel camera = model.camera.Rescaled(w, h);
      SensorOptions sensor;
      sensor.exposure = 1;
      sensor.photons_per_unit = noise.photons_per_unit;
      sensor.read_noise = noise.read_noise;
      sensor.saturation = 1e30;
      sensor.bits = 0;
      sensor.seed = seed + static_cast<std::uint64_t>(i);
      cv::Mat contiguous = image.isContinuous() ? image : image.clone();
      using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
      const Eigen::Map<const RowMajor> in(contiguous.ptr<float>(), static_cast<Eigen::Index>(w) * h, c);
      const RowMajor noisy = ApplySensor(Eigen::MatrixXf(in), w, h, camera, sensor);
      image = cv::Mat(h, w, CV_32FC(c));
      Eigen::Map<RowMajor>(image.ptr<float>(), static_cast<Eigen::Index>(w) * h, c) = noisy;
    }
    const ModelFrame mf = PrepareModelFrame(image, rec.linear, model.camera, model.input, t.image_width,
                                            t.image_height, rec.path + " frame " + std::to_string(i));
    std::vector<std::uint8_t> valid;
    const Eigen::MatrixXf y = GatherKeptPixels(t, mf, &valid);
    if (y.cols() != 1) throw std::runtime_error(rec.path + ": frames must be one-channel for a mono model");
    set.y.col(i) = y.col(0);
    for (std::size_t k = 0; k < valid.size(); ++k) valid_all[k] = valid_all[k] && valid[k];
  }
  for (std::uint8_t v : valid_all) set.invalid_pixels += v == 0;
  const int ref = spec.reference_frame;
  const int f = frames - 1;
  set.dy.resize(model.kept_pixels(), f);
  set.truth.resize(model.kept_texels(), f);
  set.mask.assign(t.grid.size(), 0);
  for (int texel : t.kept_texels) set.mask[texel] = 1;
  for (int i = 0, j = 0; i < frames; ++i) {
    if (i == ref) continue;
    set.dy.col(j) = set.y.col(i) - set.y.col(ref);
    for (int k = 0; k < model.kept_pixels(); ++k)
      if (!valid_all[k]) set.dy(k, j) = 0;
    const Eigen::VectorXd truth_full = TruthOnGrid(rec.truth[i], t.grid, scene_path) -
                                       TruthOnGrid(rec.truth[ref], t.grid, scene_path);
    for (int k = 0; k < model.kept_texels(); ++k)
      set.truth(k, j) = truth_full[t.kept_texels[k]] * rec.exposure;
    set.frame_index.push_back(i);
    set.has_occluder.push_back(rec.has_occluder[i]);
    set.direction.push_back(rec.occluder_direction[i]);
    ++j;
  }
  return set;
}

Eigen::VectorXd Full(const Transport& t, const Eigen::Ref<const Eigen::VectorXd>& kept) {
  Eigen::VectorXd full = Eigen::VectorXd::Zero(t.grid.size());
  for (std::size_t k = 0; k < t.kept_texels.size(); ++k) full[t.kept_texels[k]] = kept[static_cast<Eigen::Index>(k)];
  return full;
}

MapErrors Errors(const Model& model, const TestSet& set, const Eigen::MatrixXd& dx) {
  const Transport& t = model.transport;
  std::vector<double> rmse, ssim, loc;
  double se = 0, st = 0;
  for (Eigen::Index j = 0; j < dx.cols(); ++j) {
    const Eigen::VectorXd e = Full(t, dx.col(j)), tr = Full(t, set.truth.col(j));
    rmse.push_back(MaskedRmse(e, tr, set.mask));
    ssim.push_back(MaskedSsim(t.grid, e, tr, set.mask));
    se += (dx.col(j) - set.truth.col(j)).squaredNorm();
    st += set.truth.col(j).squaredNorm();
    if (set.has_occluder[j]) {
      const Eigen::VectorXd s = Smoothed(t.grid, e, set.mask);
      int best = -1;
      for (int texel : t.kept_texels)
        if (best < 0 || s[texel] < s[best]) best = texel;
      loc.push_back(AngleBetweenDeg(t.grid.CenterDirection(best / t.grid.width, best % t.grid.width), set.direction[j]));
    }
  }
  MapErrors out;
  out.rmse = Mean(rmse);
  out.rel_rmse = st > 0 ? std::sqrt(se / st) : NAN;
  const double dot = (dx.array() * set.truth.array()).sum(), dd = dx.squaredNorm();
  if (dd > 0 && st > 0) {
    out.scale = dot / dd;
    out.rel_rmse_scaled = (out.scale * dx - set.truth).norm() / std::sqrt(st);
  }
  out.ssim = Mean(ssim);
  if (!loc.empty()) {
    out.loc_median_deg = Median(loc);
    out.loc_max_deg = *std::max_element(loc.begin(), loc.end());
  }
  return out;
}

SolverRun RunSolver(SolverFactory* factory, const SolverOptions& options, const Model& model, const TestSet& set,
                    int min_samples, double seconds_budget) {
  SolverRun run;
  run.options = options;
  run.label = options.Label();
  std::unique_ptr<DifferentialSolver> solver = factory->Make(options);
  run.cost = solver->cost();
  const auto f = static_cast<int>(set.dy.cols());
  run.dx.resize(model.kept_texels(), f);
  std::vector<double> first_pass;
  Eigen::MatrixXd dx;
  solver->Reset();
  for (int j = 0; j < f; ++j) {
    const auto a = Clock::now();
    const SolveStatus status = solver->Solve(set.dy.col(j), &dx);
    first_pass.push_back(Seconds(a, Clock::now()));
    if (!status.ok())
      throw std::runtime_error(fmt::format("solver {} failed on frame {}: {}", run.label, set.frame_index[j],
                                           status.message));
    run.dx.col(j) = dx.col(0);
  }
  // Timing passes over the frames in order (Reset first, so a warm start
  // follows the sequence as in the first pass), until min_samples and no
  // more than the budget; a solver whose first pass exceeded the budget is
  // timed on that pass.
  std::vector<double> samples;
  const double first_total = std::accumulate(first_pass.begin(), first_pass.end(), 0.0);
  if (first_total >= seconds_budget) {
    samples = first_pass;
  } else {
    const auto start = Clock::now();
    while (static_cast<int>(samples.size()) < min_samples || Seconds(start, Clock::now()) < 0.25 * seconds_budget) {
      solver->Reset();
      for (int j = 0; j < f; ++j) {
        const auto a = Clock::now();
        solver->Solve(set.dy.col(j), &dx);
        samples.push_back(Seconds(a, Clock::now()));
      }
      if (Seconds(start, Clock::now()) > seconds_budget) break;
    }
  }
  run.samples = static_cast<int>(samples.size());
  run.t_median_ms = 1e3 * Median(samples);
  run.t_p99_ms = 1e3 * Percentile(samples, 0.99);
  run.errors = Errors(model, set, run.dx);
  return run;
}

void MarkPareto(std::vector<SolverRun>* runs) {
  for (SolverRun& a : *runs) {
    a.pareto = true;
    a.dominated_by.clear();
    for (const SolverRun& b : *runs) {
      if (&a == &b || !(b.t_median_ms < a.t_median_ms)) continue;
      if (b.errors.rmse < a.errors.rmse * (1 - kParetoTolerance)) a.pareto = false;
      if (b.errors.rmse < a.errors.rmse && a.dominated_by.empty()) a.dominated_by = b.label;
    }
  }
}

MachineLimits MeasureMachine(const Model& model) {
  MachineLimits m;
  m.cpu = CpuModel();
  {
    // A read-only stream (what a matrix-vector product does with its
    // matrix): 128 independent float accumulators, so that the adds never
    // wait on each other and only memory limits the rate.
    constexpr int kLanes = 128;
    Eigen::VectorXf buffer = Eigen::VectorXf::Constant(64 << 20, 1.0f);  // 256 MiB, pages touched
    const Eigen::Map<const Eigen::MatrixXf> blocks(buffer.data(), kLanes, buffer.size() / kLanes);
    double best = INFINITY, sink = 0;
    for (int r = 0; r < 6; ++r) {
      const auto a = Clock::now();
      Eigen::Matrix<float, kLanes, 1> acc = Eigen::Matrix<float, kLanes, 1>::Zero();
      for (Eigen::Index j = 0; j < blocks.cols(); ++j) acc += blocks.col(j);
      best = std::min(best, Seconds(a, Clock::now()));
      sink += acc.sum();
    }
    m.read_bandwidth = static_cast<double>(buffer.size()) * sizeof(float) / best;
    if (sink == 42) Log()->debug("sink");
  }
  {
    const Eigen::MatrixXf& A = model.transport.A[0];
    const Eigen::VectorXf y = Eigen::VectorXf::Ones(A.rows());
    Eigen::VectorXf z(A.cols());
    double best = INFINITY;
    for (int r = 0; r < 20; ++r) {
      const auto a = Clock::now();
      z.noalias() = A.transpose() * y;
      best = std::min(best, Seconds(a, Clock::now()));
    }
    m.gemv_bandwidth = static_cast<double>(A.size()) * sizeof(float) / best;
  }
  m.bandwidth = std::max(m.read_bandwidth, m.gemv_bandwidth);
  {
    const int n = 2048;
    const Eigen::MatrixXf a = Eigen::MatrixXf::Random(n, n), b = Eigen::MatrixXf::Random(n, n);
    Eigen::MatrixXf c(n, n);
    double best = INFINITY;
    for (int r = 0; r < 3; ++r) {
      const auto t0 = Clock::now();
      c.noalias() = a * b;
      best = std::min(best, Seconds(t0, Clock::now()));
    }
    m.gemm_flops = 2.0 * n * n * n / best;
  }
  return m;
}

LoadedModel GetModel(const ReportSpec& spec, const std::string& scene_path, bool quiet) {
  LoadedModel out;
  out.scene_path = scene_path;
  out.scene = LoadScene(scene_path);
  const std::string cache = CachePathFor(spec, scene_path);
  std::string reason;
  if (ModelIsUpToDate(cache, out.scene.hash, &reason)) {
    out.model = LoadModel(cache);
    return out;
  }
  Log()->info("building the model of '{}' into '{}' ({})", scene_path, cache, reason);
  fs::create_directories(spec.model_cache);
  const auto a = Clock::now();
  Transport transport = BuildTransport(out.scene, MakeProgressPrinter("transport", "px", quiet));
  out.model = BuildModel(std::move(transport), out.scene);
  SaveModel(out.model, cache);
  out.build_seconds = Seconds(a, Clock::now());
  return out;
}

std::vector<SolverRun> CompareSolvers(const Model& model, const TestSet& set, const std::vector<SolverOptions>& settings,
                                      const ReportSpec& spec, const MachineLimits& machine, SolverFactory* factory,
                                      Eigen::MatrixXd* exact_out) {
  SolverOptions exact_options;
  exact_options.kind = SolverKind::kCholeskyDouble;
  auto exact = factory->Make(exact_options);
  Eigen::MatrixXd& dx_exact = *exact_out;
  dx_exact.resize(model.kept_texels(), set.dy.cols());
  Eigen::MatrixXd one;
  for (Eigen::Index j = 0; j < set.dy.cols(); ++j) {
    exact->Solve(set.dy.col(j), &one);
    dx_exact.col(j) = one.col(0);
  }
  // Warm-up, untimed: the first solver timed straight after the machine
  // measurement (which streams and frees 256 MiB) ran about 1.5x slower
  // than the same solver later in the same run; one second of the default
  // solve first makes the order of the solvers irrelevant.
  if (set.dy.cols() > 0) {
    auto solver = factory->Make(SolverOptions{});
    const auto start = Clock::now();
    for (Eigen::Index j = 0; Seconds(start, Clock::now()) < 1.0; j = (j + 1) % set.dy.cols())
      solver->Solve(set.dy.col(j), &one);
  }
  std::vector<SolverRun> runs;
  for (const SolverOptions& o : settings) {
    Log()->info("report: solver {}", o.Label());
    SolverRun run = RunSolver(factory, o, model, set, spec.min_samples, spec.seconds_per_solver);
    run.dev_exact = RelDiff(run.dx, dx_exact);
    run.floor_ms = 1e3 * run.cost.bytes_per_frame / machine.bandwidth;
    run.bandwidth_fraction = run.floor_ms / run.t_median_ms;
    run.gemm_fraction = run.cost.flops_per_frame / (run.t_median_ms / 1e3) / machine.gemm_flops;
    runs.push_back(std::move(run));
  }
  MarkPareto(&runs);
  return runs;
}

}  // namespace umbra::report
