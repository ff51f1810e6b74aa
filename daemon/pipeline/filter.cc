#include "daemon/pipeline/filter.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <system_error>
#include <utility>
#include <vector>

#include <spdlog/fmt/fmt.h>

#include "io/hash.h"
#include "io/matrix_cache.h"

namespace umbra {
namespace {
namespace fs = std::filesystem;

// Noise caches kept per directory, the most recently used (two per model
// and lambdas with the coarse scale; 36 MB each for the demo, bfloat16).
constexpr int kCachedFiles = 16;

// Everything the propagation depends on: the model file's contents, the
// lambdas its factor was made at, the smoothing, the shapes.
std::uint64_t NoiseKey(const Model& model, double smoothing_deg, double cut_sigmas) {
  std::vector<unsigned char> bytes;
  auto add = [&](const auto& v) {
    const auto* p = reinterpret_cast<const unsigned char*>(&v);
    bytes.insert(bytes.end(), p, p + sizeof v);
  };
  add(model.content_hash);
  add(model.regularization.lambda_s);
  add(model.regularization.lambda_r);
  add(smoothing_deg);
  if (cut_sigmas != 3) add(cut_sigmas);  // (3, every cache before the cut was a parameter: their keys stay)
  add(static_cast<std::int64_t>(model.kept_texels()));
  add(static_cast<std::int64_t>(model.kept_pixels()));
  // Bump when TexelNoise's formula or S changes. 2: S from SphereSmoother (a
  // texel on the cut's edge may fall the other side of it than before).
  const char tag[] = "texel-noise-2";
  bytes.insert(bytes.end(), tag, tag + sizeof tag);
  return FastHash64(bytes.data(), bytes.size());
}

// Keeps the newest kCachedFiles noise caches of the directory.
void PruneCaches(const fs::path& dir) {
  std::error_code ec;
  std::vector<std::pair<fs::file_time_type, fs::path>> files;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.rfind("noise-", 0) == 0 && entry.path().extension() == ".umbracache")
      files.emplace_back(fs::last_write_time(entry.path(), ec), entry.path());
  }
  if (static_cast<int>(files.size()) <= kCachedFiles) return;
  std::sort(files.begin(), files.end());
  for (size_t i = 0; i + kCachedFiles < files.size(); ++i) fs::remove(files[i].second, ec);
}

// Cameras of one model (the same file, lambdas and smoothing) in one process
// share one propagation: it is never modified, and it is half as large as A
// (35.7 MB for the demo). Per key, the first camera forms (or reads) it while the
// others wait for it instead of forming their own copy; an entry whose last
// holder is gone is formed again. Entries stay (a process has few models).
struct SharedNoise {
  std::mutex mutex;
  std::weak_ptr<const Bf16Matrix> held;
};

std::shared_ptr<SharedNoise> SharedNoiseFor(std::uint64_t key) {
  static std::mutex registry_mutex;
  static std::map<std::uint64_t, std::shared_ptr<SharedNoise>> registry;
  const std::lock_guard<std::mutex> lock(registry_mutex);
  std::shared_ptr<SharedNoise>& entry = registry[key];
  if (!entry) entry = std::make_shared<SharedNoise>();
  return entry;
}

TexelNoise FormOrReadNoise(const Model& model, const SphereSmoother& smoother, std::uint64_t key,
                           const std::string& cache_dir, std::string* note);

// S as a sparse matrix only where the propagation is formed (3.6 MB at the
// fine scale: not kept).
TexelNoise MakeNoise(const Model& model, const SphereSmoother& smoother, double smoothing_deg, double cut_sigmas,
                     const std::string& cache_dir, std::string* note) {
  if (model.content_hash == 0) {
    *note = "formed (the model is not from a file: not cached)";
    return TexelNoise(model, smoother.Matrix());
  }
  const std::uint64_t key = NoiseKey(model, smoothing_deg, cut_sigmas);
  const std::shared_ptr<SharedNoise> shared = SharedNoiseFor(key);
  const std::lock_guard<std::mutex> lock(shared->mutex);
  if (std::shared_ptr<const Bf16Matrix> held = shared->held.lock();
      held && held->rows() == model.kept_texels() && held->cols() == model.kept_pixels()) {
    *note = "shared with another camera of this model";
    return TexelNoise(std::move(held), 0.0);
  }
  TexelNoise noise = FormOrReadNoise(model, smoother, key, cache_dir, note);
  shared->held = noise.shared_gain_squared();
  return noise;
}

TexelNoise FormOrReadNoise(const Model& model, const SphereSmoother& smoother, std::uint64_t key,
                           const std::string& cache_dir, std::string* note) {
  if (cache_dir.empty()) {
    *note = "formed (no cache directory)";
    return TexelNoise(model, smoother.Matrix());
  }
  const fs::path path = fs::path(cache_dir) / fmt::format("noise-{:016x}.umbracache", key);
  const auto start = std::chrono::steady_clock::now();
  Bf16Matrix cached;
  std::string why;
  if (ReadMatrixCache(path.string(), key, model.kept_texels(), model.kept_pixels(), &cached, &why)) {
    // Used now: PruneCaches removes the least recently used, not the oldest formed.
    std::error_code ec;
    fs::last_write_time(path, fs::file_time_type::clock::now(), ec);
    *note = "read from " + path.string();
    return TexelNoise(std::move(cached), std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  TexelNoise noise(model, smoother.Matrix());
  try {
    std::error_code ec;
    fs::create_directories(cache_dir, ec);
    WriteMatrixCache(path.string(), key, noise.gain_squared());
    PruneCaches(cache_dir);
    *note = "formed, saved to " + path.string() + " for the next start";
  } catch (const std::exception& e) {
    *note = fmt::format("formed (not cached: {})", e.what());
  }
  return noise;
}

}  // namespace

FilterStage::FilterStage(const Model& model, double smoothing_deg, const FilterOptions& options,
                         const std::string& cache_dir, double cut_sigmas)
    : smoother_(model.transport.grid, model.transport.kept_texels, smoothing_deg, cut_sigmas),
      texels_(model.kept_texels()),
      noise_(MakeNoise(model, smoother_, smoothing_deg, cut_sigmas, cache_dir, &noise_note_)),
      filter_(options),
      uncompensated_(options) {}

void FilterStage::SetReferenceMap(const Eigen::VectorXd& reference_map) {
  reference_smooth_ = reference_map.size() == texels_ ? smoother_.Apply(reference_map) : Eigen::VectorXd();
  uncompensated_.Reset();
}

void FilterStage::SetVariances(Eigen::VectorXd var_frame, Eigen::VectorXd var_common) {
  var_frame_ = std::move(var_frame);
  var_common_ = std::move(var_common);
}

Eigen::VectorXd FilterStage::Update(const Eigen::VectorXd& luminance, double gain_offset) {
  Eigen::VectorXd d = smoother_.Apply(luminance);
  filter_.Update(d, var_frame_, var_common_);
  if (reference_smooth_.size() == d.size())
    uncompensated_.Update(d + (std::isfinite(gain_offset) ? gain_offset : 0.0) * reference_smooth_, var_frame_,
                          var_common_);
  return d;
}

}  // namespace umbra
