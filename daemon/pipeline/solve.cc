#include "daemon/pipeline/solve.h"

#include <chrono>
#include <utility>

#include <spdlog/spdlog.h>

#include "daemon/logging.h"
#include "daemon/pipeline/preprocess.h"

namespace umbra {
namespace {
double Ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
}
}  // namespace

SolveStage::SolveStage(Model* model, std::string camera_name) : model_(model), camera_name_(std::move(camera_name)) {}

void SolveStage::Restore() {
  if (!original_systems_.empty()) model_->systems = std::move(original_systems_);
  original_systems_.clear();
  folded_.clear();
}

void SolveStage::Fold(const std::vector<std::uint8_t>& ref_valid) {
  Restore();
  std::vector<int> bad;
  for (size_t i = 0; i < ref_valid.size(); ++i)
    if (!ref_valid[i]) bad.push_back(static_cast<int>(i));
  if (bad.empty()) return;
  const auto start = std::chrono::steady_clock::now();
  std::vector<ChannelSystem> reduced = model_->systems;
  try {
    for (size_t c = 0; c < reduced.size(); ++c) {
      const Eigen::MatrixXf& A = model_->transport.A[c];
      Eigen::MatrixXd rows(static_cast<Eigen::Index>(bad.size()), A.cols());
      for (size_t k = 0; k < bad.size(); ++k) rows.row(static_cast<Eigen::Index>(k)) = A.row(bad[k]).cast<double>();
      reduced[c].B.noalias() -= rows.transpose() * rows;
      reduced[c].b_norm = reduced[c].B.norm();
      reduced[c].factor = FactorSpd(reduced[c].B, fmt::format("camera '{}' without {} reference-excluded pixels",
                                                              camera_name_, bad.size()));
    }
  } catch (const std::exception& e) {
    // Keep the full model: those pixels then go through the per-frame update.
    DaemonLogger()->warn("camera '{}': cannot remove the reference's {} unusable pixels from the model ({}); they are "
                         "excluded frame by frame instead",
                         camera_name_, bad.size(), e.what());
    return;
  }
  original_systems_ = std::move(model_->systems);
  model_->systems = std::move(reduced);
  folded_.assign(ref_valid.size(), 0);
  for (int i : bad) folded_[i] = 1;
  DaemonLogger()->info("camera '{}': {} model pixels unusable in the reference (saturated or invalid) removed from "
                       "the model in {:.0f} ms",
                       camera_name_, bad.size(), Ms(start));
}

SolveOutcome SolveStage::Solve(const Eigen::MatrixXf& y, const Eigen::MatrixXf& reference, float gain,
                               std::vector<std::uint8_t>* valid) const {
  SolveOutcome out;
  Eigen::MatrixXf dy = y - gain * reference;
  for (size_t i = 0; i < folded_.size(); ++i)
    if (folded_[i]) {  // out of the model: contributes nothing, needs no per-frame exclusion
      dy.row(static_cast<Eigen::Index>(i)).setZero();
      (*valid)[i] = 1;
    }
  Eigen::MatrixXd dx;
  const auto start = std::chrono::steady_clock::now();
  const SolveStatus status = SolveDifferential(*model_, dy, *valid, &dx);
  out.solve_ms = Ms(start);
  out.excluded_pixels = status.excluded_pixels;
  if (!status.ok() || !dx.allFinite()) {
    out.failure = status.ok() ? "non-finite map" : status.message;
    return out;
  }
  out.ok = true;
  out.luminance = dx.cols() == 3 ? Eigen::VectorXd(dx * Rec709Weights().cast<double>()) : Eigen::VectorXd(dx.col(0));
  return out;
}

}  // namespace umbra
