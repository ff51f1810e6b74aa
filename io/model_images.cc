#include "io/model_images.h"

#include <algorithm>
#include <filesystem>

#include <spdlog/fmt/fmt.h>

#include "estimator/conventions.h"
#include "estimator/limits.h"
#include "io/exr_io.h"
#include "io/image_io.h"

namespace umbra {

void WriteAlbedoImage(const std::string& path, const Transport& t, const Eigen::VectorXd& albedo,
                      const std::vector<std::uint8_t>& fitted, const std::map<std::string, std::string>& attributes) {
  EnvImage image = EnvImage::Zeros(t.image_height, t.image_width, 1);
  image.mask.assign(static_cast<size_t>(t.image_width) * t.image_height, 0);
  for (size_t i = 0; i < t.kept_pixels.size(); ++i) {
    const int p = t.kept_pixels[i];
    image.data[static_cast<size_t>(p)] = static_cast<float>(albedo[static_cast<Eigen::Index>(i)]);
    image.mask[static_cast<size_t>(p)] = i < fitted.size() ? fitted[i] : 0;
  }
  WriteEnvExr(path, image, attributes);
  const int scale = std::max(1, 256 / std::max(t.image_width, t.image_height));
  std::filesystem::path preview(path);
  preview.replace_extension(".png");
  const Eigen::Map<const Eigen::MatrixXf> values(image.data.data(), static_cast<Eigen::Index>(image.data.size()), 1);
  WriteModelImagePng(preview.string(), values, t.image_width, t.image_height, image.mask, PreviewKind::kAbsolute,
                     scale);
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
  const int width = model.transport.image_width, height = model.transport.image_height;
  ModelFrame frame = LoadModelFrame(path, model.camera, model.input, width, height);
  if (frame.native_width < width || frame.native_height < height)
    throw std::runtime_error(fmt::format("'{}': frame is {}x{}, smaller than the model image {}x{} (the camera is "
                                         "{}x{})",
                                         path, frame.native_width, frame.native_height, width, height,
                                         model.camera.width, model.camera.height));
  float largest = 0;
  Eigen::Index largest_at = -1;
  for (Eigen::Index p = 0; p < frame.values.rows(); ++p) {
    if (!frame.valid.empty() && !frame.valid[static_cast<std::size_t>(p)]) continue;
    const float value = frame.values.row(p).cwiseAbs().maxCoeff();
    if (value > largest) {
      largest = value;
      largest_at = p;
    }
  }
  if (largest_at >= 0 && largest > limits::kMaxFrameValue)
    throw std::runtime_error(fmt::format("'{}': model pixel ({}, {}) has the value {:g}, beyond the {:g} a frame "
                                         "may hold (linear units)",
                                         path, largest_at % width, largest_at / width, largest,
                                         limits::kMaxFrameValue));
  bool any_positive = false;
  for (Eigen::Index p = 0; p < frame.values.rows() && !any_positive; ++p)
    if (frame.valid.empty() || frame.valid[static_cast<std::size_t>(p)])
      any_positive = frame.values.row(p).maxCoeff() > 0;
  if (!any_positive)
    throw std::runtime_error(fmt::format("'{}': no valid pixel has a positive value (the frame is all zero, "
                                         "negative or invalid): nothing to solve from",
                                         path));
  return frame;
}

}  // namespace umbra
