// Between the model's vectors and full images: a solve works on kept texels
// and kept pixels (estimator/transport.h); files, previews and frames are
// whole images. Also the header attributes every written map carries, and
// loading a frame for a model's camera.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/model.h"
#include "io/exr_io.h"
#include "io/image_io.h"

namespace umbra {

// x: [kept_texels x C] -> full H x W x C image, dropped texels 0 and masked.
EnvImage KeptToEnvImage(const Transport& transport, const Eigen::MatrixXd& x);
// Full image -> [kept_texels x C] (channels as in the image).
Eigen::MatrixXd EnvImageToKept(const Transport& transport, const EnvImage& image);
// A frame's values at the kept pixels, [kept_pixels x channels], and validity.
Eigen::MatrixXf GatherKeptPixels(const Transport& transport, const ModelFrame& frame, std::vector<std::uint8_t>* valid);
// Kept-pixel values scattered back to a full model image (others 0).
Eigen::MatrixXf ScatterKeptPixels(const Transport& transport, const Eigen::MatrixXf& kept);

// A per-pixel albedo [kept_pixels] as an EXR in model-image space (channel
// Y, 0 where the model keeps no pixel; a mask channel from `fitted`, 1 =
// fitted from frames) with `attributes`, and its PNG preview next to it
// (FILE.png, auto-exposed). Throws like WriteEnvExr.
void WriteAlbedoImage(const std::string& path, const Transport& transport, const Eigen::VectorXd& albedo,
                      const std::vector<std::uint8_t>& fitted, const std::map<std::string, std::string>& attributes);

// Header attributes for output maps: conventions version, kind, lambdas,
// scene hash, env size.
std::map<std::string, std::string> MapAttributes(const Model& model, const std::string& kind);

// Loads a frame for a model, checking it against the model's camera, and
// refuses (std::runtime_error naming the file) what no solve can use: a frame
// smaller than the model image (a 1x1 frame has the camera's aspect too), no
// valid pixel with a positive value (all zero, all negative or all invalid),
// or a valid pixel beyond limits::kMaxFrameValue (3e38 "converged" to a map
// of 8.7e36). Non-finite pixels stay excluded per pixel, as in LoadModelFrame.
ModelFrame LoadFrameForModel(const Model& model, const std::string& path);

}  // namespace umbra
