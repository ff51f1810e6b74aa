// Shared plumbing of the executables: logging sinks, a terminal progress
// bar, conversions between the model's kept-texel/kept-pixel vectors and
// full images, and map attributes.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "daemon/outputs.h"  // JsonString
#include "estimator/model.h"
#include "estimator/progress.h"
#include "io/exr_io.h"
#include "io/image_io.h"

namespace umbra {

// Creates the named loggers (cli, transport, solver, io) on one sink:
// the journal (with priorities, syslog identifier `ident`) when
// JOURNAL_STREAM is set (a systemd service), coloured stderr otherwise.
// Also creates the daemon's loggers (estimator, umbrad, v4l2). Level from
// `level` ("" = SPDLOG_LEVEL or info).
void SetupLogging(const std::string& level, const std::string& ident = "umbra");

// A progress printer: a redrawn bar on a terminal, a log line every 10%
// otherwise; nothing when quiet.
ProgressCallback MakeProgressPrinter(const std::string& label, const std::string& unit, bool quiet);

// x: [kept_texels x C] -> full H x W x C image, dropped texels 0 and masked.
EnvImage KeptToEnvImage(const Transport& transport, const Eigen::MatrixXd& x);
// Full image -> [kept_texels x C] (channels as in the image).
Eigen::MatrixXd EnvImageToKept(const Transport& transport, const EnvImage& image);
// A frame's values at the kept pixels, [kept_pixels x channels], and validity.
Eigen::MatrixXf GatherKeptPixels(const Transport& transport, const ModelFrame& frame, std::vector<std::uint8_t>* valid);
// Kept-pixel values scattered back to a full model image (others 0).
Eigen::MatrixXf ScatterKeptPixels(const Transport& transport, const Eigen::MatrixXf& kept);

// Header attributes for output maps: conventions version, kind, lambdas,
// scene hash, env size.
std::map<std::string, std::string> MapAttributes(const Model& model, const std::string& kind);

// Loads a frame for a model, checking it against the model's camera.
ModelFrame LoadFrameForModel(const Model& model, const std::string& path);


}  // namespace umbra
