#include "daemon/pipeline/reference.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <utility>

#include "daemon/pipeline/preprocess.h"
#include "estimator/neighbourhood.h"
#include "estimator/null_calibration.h"

namespace umbra {

ReferenceOptions ReferenceOptionsOf(const CameraConfig& camera) {
  ReferenceOptions o;
  o.policy = camera.reference;
  o.frames = camera.reference_frames;
  o.time_constant_s = camera.reference_time_constant_s;
  o.lag_frames = camera.reference_lag_frames;
  o.noise = camera.noise;
  return o;
}

ReferenceStage::ReferenceStage(ReferenceOptions options, int kept_pixels, Eigen::MatrixXf file_reference,
                               std::vector<std::uint8_t> file_valid)
    : options_(options),
      kept_pixels_(kept_pixels),
      pixel_noise_(kept_pixels, options.noise),
      file_ref_(std::move(file_reference)),
      file_valid_(std::move(file_valid)) {
  if (options_.policy == ReferencePolicy::kFile &&
      (file_ref_.rows() != kept_pixels || file_valid_.size() != static_cast<size_t>(kept_pixels))) {
    std::fprintf(stderr, "ReferenceStage: policy file needs a reference of %d kept pixels, got %ld (%zu valid)\n",
                 kept_pixels, static_cast<long>(file_ref_.rows()), file_valid_.size());
    std::abort();  // a programming bug: the pipeline loads the file before building the stage
  }
}

namespace {

// The luminance of y with the pixels `valid` excludes as NaN: PixelNoise
// counts non-finite values as missing.
Eigen::VectorXf MaskedLuminance(const Eigen::MatrixXf& y, const std::vector<std::uint8_t>& valid) {
  Eigen::VectorXf lum = Luminance(y);
  for (size_t i = 0; i < valid.size() && i < static_cast<size_t>(lum.size()); ++i)
    if (!valid[i]) lum[static_cast<Eigen::Index>(i)] = std::numeric_limits<float>::quiet_NaN();
  return lum;
}

}  // namespace

bool ReferenceStage::Collect(const Eigen::MatrixXf& y, const std::vector<std::uint8_t>& valid, double fps) {
  if (ready_) return false;
  if (collected_ == 0) {
    sum_ = Eigen::MatrixXd::Zero(y.rows(), y.cols());
    collect_valid_.assign(valid.size(), 1);
  }
  sum_ += y.cast<double>();
  for (size_t i = 0; i < valid.size(); ++i) collect_valid_[i] = collect_valid_[i] && valid[i];
  frames_.push_back(y);
  luminance_.push_back(MaskedLuminance(y, valid));  // a pixel unusable in one frame is missing in that one only
  ++collected_;
  if (collected_ < std::max(2, options_.frames)) return false;
  ready_ = true;
  Eigen::MatrixXf luminance(y.rows(), collected_);
  for (int k = 0; k < collected_; ++k) luminance.col(k) = luminance_[k];
  luminance_.clear();
  pixel_noise_.Initialise(luminance);  // K >= 2 and the row count are guaranteed here
  if (options_.policy == ReferencePolicy::kFile) {
    y_ref_ = file_ref_;
    ref_valid_ = file_valid_;
  } else {
    y_ref_ = (sum_ / collected_).cast<float>();
    ref_valid_ = collect_valid_;
  }
  if (options_.policy == ReferencePolicy::kEma)
    ema_alpha_ = 1 - std::exp(-1.0 / (fps * std::max(1e-3, options_.time_constant_s)));
  return true;
}

const Eigen::MatrixXf& ReferenceStage::reference() const {
  if (options_.policy == ReferencePolicy::kLag && !lag_.empty()) return lag_.front();
  return y_ref_;
}

const std::vector<std::uint8_t>& ReferenceStage::reference_valid() const {
  if (options_.policy == ReferencePolicy::kLag && !lag_valid_.empty()) return lag_valid_.front();
  return ref_valid_;
}

bool ReferenceStage::Update(const Eigen::MatrixXf& y, const std::vector<std::uint8_t>& valid, bool detecting) {
  bool noise_changed = false;
  if (!detecting && pixel_noise_.UpdateEventFree(MaskedLuminance(y, valid))) {
    noise_changed = true;
    ++noise_updates_;
  }
  if (options_.policy == ReferencePolicy::kEma && !detecting) {
    const float a = static_cast<float>(ema_alpha_);
    for (Eigen::Index i = 0; i < y.rows(); ++i)
      if (valid[i]) y_ref_.row(i) = (1 - a) * y_ref_.row(i) + a * y.row(i);
  } else if (options_.policy == ReferencePolicy::kLag) {
    lag_.push_back(y);
    lag_valid_.push_back(valid);
    while (static_cast<int>(lag_.size()) > std::max(1, options_.lag_frames)) {
      lag_.pop_front();
      lag_valid_.pop_front();
    }
  }
  return noise_changed;
}

void ReferenceStage::Reset() {
  ready_ = false;
  collected_ = 0;
  lag_.clear();
  lag_valid_.clear();
  frames_.clear();
  luminance_.clear();
  noise_updates_ = 0;
  pixel_noise_ = PixelNoise(kept_pixels_, options_.noise);
}

std::vector<Eigen::MatrixXf> ReferenceStage::LeaveOneOutFrames() const {
  const int k_frames = static_cast<int>(frames_.size());
  if (k_frames < 2 || !ready()) return {};
  const Eigen::Index pixels = frames_.front().rows(), channels = frames_.front().cols();
  // LeaveOneOutDifferences gives each difference a fixed reference's live
  // variance, var (1 + 1/K); the policy's may differ (file, lag: 2 var).
  const double to_policy = std::sqrt(DifferenceVarianceFactor() / (1.0 + 1.0 / k_frames));
  const std::vector<double>& gains = pixel_noise_.reference_gains();
  std::vector<Eigen::MatrixXf> out(static_cast<size_t>(k_frames), Eigen::MatrixXf(pixels, channels));
  for (Eigen::Index c = 0; c < channels; ++c) {
    Eigen::MatrixXf column_frames(pixels, k_frames);
    for (int k = 0; k < k_frames; ++k) column_frames.col(k) = frames_[k].col(c);
    const Eigen::MatrixXf loo = LeaveOneOutDifferences(column_frames, gains) * static_cast<float>(to_policy);
    if (loo.cols() != k_frames) return {};  // gains of another size: no differences
    for (int k = 0; k < k_frames; ++k) out[static_cast<size_t>(k)].col(c) = loo.col(k);
  }
  return out;
}

double ReferenceStage::DifferenceVarianceFactor() const {
  switch (options_.policy) {
    case ReferencePolicy::kFixed: return 1.0 + 1.0 / std::max(1, collected_);
    case ReferencePolicy::kFile: return 2.0;
    case ReferencePolicy::kEma: return 1.0 + ema_alpha_ / (2 - ema_alpha_);
    case ReferencePolicy::kLag: return 2.0;
  }
  return 2.0;  // not reached: every policy is handled above
}

void ReferenceStage::TexelVariances(const TexelNoise& noise, const Eigen::VectorXd& pixel_variance,
                                    Eigen::VectorXd* var_frame, Eigen::VectorXd* var_common) const {
  // Variance() is linear in the pixel variances (and +infinity stays so under
  // a positive factor), so the shared part is var_frame scaled: one pass over
  // the propagation instead of two.
  *var_frame = noise.Variance(pixel_variance);
  switch (options_.policy) {
    case ReferencePolicy::kFixed:
      *var_common = *var_frame / std::max(1, collected_);
      break;
    case ReferencePolicy::kFile:  // a reference from another time: its noise is unknown, assume one frame's
      *var_common = *var_frame;
      break;
    case ReferencePolicy::kEma:
      *var_common = *var_frame * (ema_alpha_ / (2 - ema_alpha_));
      break;
    case ReferencePolicy::kLag:  // the reference is one other frame, independent of this one
      *var_frame = 2 * *var_frame;
      *var_common = Eigen::VectorXd::Zero(var_frame->size());
      break;
  }
}

TailFactors MeasureTailFactors(const std::vector<Eigen::MatrixXf>& loo, const std::vector<int>& kept_pixels,
                               int image_width, int image_height, const Eigen::VectorXd& dy_variance,
                               double significance) {
  const Eigen::Index pixels = static_cast<Eigen::Index>(kept_pixels.size());
  TailFactors out;
  out.factor = Eigen::VectorXd::Ones(pixels);
  const int w = image_width, h = image_height;
  if (loo.empty() || dy_variance.size() != pixels || w < 1 || h < 1) return out;
  // Per image pixel: the sum of its samples' d^2 / Var(dy_i) and their number.
  std::vector<double> square(static_cast<size_t>(w) * h, 0.0), used(square.size(), 0.0);
  double m2 = 0, m4 = 0;
  long count = 0;
  for (const Eigen::MatrixXf& dy : loo) {
    if (dy.rows() != pixels) continue;
    const Eigen::VectorXd lum = (dy.cols() == 3 ? Luminance(dy) : Eigen::VectorXf(dy.col(0))).cast<double>();
    for (Eigen::Index i = 0; i < pixels; ++i) {
      const int p = kept_pixels[static_cast<size_t>(i)];
      const double var = dy_variance[i];
      if (!(var > 0) || !std::isfinite(var) || !std::isfinite(lum[i]) || p < 0 || p >= w * h) continue;
      const double q = lum[i] * lum[i] / var;
      m2 += q;
      m4 += q * q;
      ++count;
      square[static_cast<size_t>(p)] += q;
      used[static_cast<size_t>(p)] += 1;
    }
    ++out.differences;
  }
  std::vector<double> square_sum, used_sum;
  BoxSum3x3(square, used, w, h, &square_sum, &used_sum);
  for (Eigen::Index i = 0; i < pixels; ++i) {
    const int p = kept_pixels[static_cast<size_t>(i)];
    if (p < 0 || p >= w * h) continue;
    const double n = used_sum[static_cast<size_t>(p)];
    if (n > 0)
      out.factor[i] = std::max(1.0, square_sum[static_cast<size_t>(p)] / n - significance * std::sqrt(2.0 / n));
  }
  if (count > 0 && m2 > 0) out.kurtosis = std::max(1.0, (m4 / count) / ((m2 / count) * (m2 / count)));
  return out;
}

}  // namespace umbra
