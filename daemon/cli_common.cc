#include "daemon/cli_common.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <mutex>

#include <spdlog/cfg/env.h>
#include <spdlog/fmt/fmt.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/sinks/systemd_sink.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>

#include "estimator/conventions.h"

namespace umbra {

void SetupLogging(const std::string& level, const std::string& ident) {
  std::shared_ptr<spdlog::sinks::sink> sink;
  if (std::getenv("JOURNAL_STREAM")) {
    // Under systemd: straight to the journal, with each line's priority and
    // the logger's name as the syslog identifier's suffix.
    sink = std::make_shared<spdlog::sinks::systemd_sink_mt>(ident, /*enable_formatting=*/true);
    sink->set_pattern("%n: %v");
  } else {
    sink = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
    sink->set_pattern("%^[%H:%M:%S.%e] %n %l:%$ %v");
  }
  for (const char* name : {"cli", "transport", "solver", "io", "estimator", "umbrad", "v4l2"}) {
    if (spdlog::get(name)) spdlog::drop(name);
    auto logger = std::make_shared<spdlog::logger>(name, sink);
    spdlog::register_logger(logger);
  }
  spdlog::set_default_logger(spdlog::get("cli"));
  spdlog::set_level(spdlog::level::info);
  spdlog::cfg::load_env_levels();
  if (!level.empty()) spdlog::set_level(spdlog::level::from_str(level));
}

ProgressCallback MakeProgressPrinter(const std::string& label, const std::string& unit, bool quiet) {
  if (quiet) return {};
  const bool tty = isatty(fileno(stderr));
  auto last_decile = std::make_shared<int>(-1);
  return [label, unit, tty, last_decile](std::uint64_t done, std::uint64_t total, double seconds) {
    const double fraction = total > 0 ? static_cast<double>(done) / total : 1.0;
    const double eta = fraction > 0 ? seconds * (1 - fraction) / fraction : 0;
    if (tty) {
      constexpr int kWidth = 30;
      const int filled = static_cast<int>(fraction * kWidth);
      std::string bar(filled, '=');
      if (filled < kWidth) bar += '>' + std::string(kWidth - filled - 1, ' ');
      std::fprintf(stderr, "\r%s [%s] %3.0f%% %llu/%llu %s %.1f s, ETA %.0f s ", label.c_str(), bar.c_str(),
                   100 * fraction, static_cast<unsigned long long>(done), static_cast<unsigned long long>(total),
                   unit.c_str(), seconds, eta);
      if (done >= total) std::fprintf(stderr, "\n");
      std::fflush(stderr);
      return;
    }
    const int decile = static_cast<int>(fraction * 10);
    if (decile != *last_decile) {
      *last_decile = decile;
      spdlog::get("cli")->info("{}: {:.0f}% ({}/{} {}), {:.1f} s, ETA {:.0f} s", label, 100 * fraction, done, total,
                               unit, seconds, eta);
    }
  };
}

EnvImage KeptToEnvImage(const Transport& t, const Eigen::MatrixXd& x) {
  EnvImage image = EnvImage::Zeros(t.grid.height, t.grid.width, static_cast<int>(x.cols()));
  image.mask.assign(t.grid.size(), 0);
  for (size_t k = 0; k < t.kept_texels.size(); ++k) {
    const int texel = t.kept_texels[k];
    image.mask[texel] = 1;
    for (int c = 0; c < image.channels; ++c)
      image.at(texel / t.grid.width, texel % t.grid.width, c) = static_cast<float>(x(static_cast<Eigen::Index>(k), c));
  }
  return image;
}

Eigen::MatrixXd EnvImageToKept(const Transport& t, const EnvImage& image) {
  Eigen::MatrixXd x(static_cast<Eigen::Index>(t.kept_texels.size()), image.channels);
  for (size_t k = 0; k < t.kept_texels.size(); ++k) {
    const int texel = t.kept_texels[k];
    for (int c = 0; c < image.channels; ++c)
      x(static_cast<Eigen::Index>(k), c) = image.at(texel / t.grid.width, texel % t.grid.width, c);
  }
  return x;
}

Eigen::MatrixXf GatherKeptPixels(const Transport& t, const ModelFrame& frame, std::vector<std::uint8_t>* valid) {
  Eigen::MatrixXf y(static_cast<Eigen::Index>(t.kept_pixels.size()), frame.channels);
  if (valid) valid->resize(t.kept_pixels.size());
  for (size_t k = 0; k < t.kept_pixels.size(); ++k) {
    y.row(static_cast<Eigen::Index>(k)) = frame.values.row(t.kept_pixels[k]);
    if (valid) (*valid)[k] = frame.valid.empty() ? 1 : frame.valid[t.kept_pixels[k]];
  }
  return y;
}

Eigen::MatrixXf ScatterKeptPixels(const Transport& t, const Eigen::MatrixXf& kept) {
  Eigen::MatrixXf full = Eigen::MatrixXf::Zero(t.image_width * t.image_height, kept.cols());
  for (size_t k = 0; k < t.kept_pixels.size(); ++k) full.row(t.kept_pixels[k]) = kept.row(static_cast<Eigen::Index>(k));
  return full;
}

std::map<std::string, std::string> MapAttributes(const Model& model, const std::string& kind) {
  return {{"conventions_version", std::to_string(kConventionsVersion)},
          {"kind", kind},
          {"lambda_s", fmt::format("{:.6g}", model.regularization.lambda_s)},
          {"lambda_r", fmt::format("{:.6g}", model.regularization.lambda_r)},
          {"scene_hash", model.scene_hash},
          {"env", fmt::format("{}x{}", model.transport.grid.height, model.transport.grid.width)},
          {"signs", kind == "differential" ? "negative = light blocked since the reference" : "absolute radiance"}};
}

ModelFrame LoadFrameForModel(const Model& model, const std::string& path) {
  return LoadModelFrame(path, model.camera, model.input, model.transport.image_width, model.transport.image_height);
}


}  // namespace umbra
