#include "daemon/pipeline/detect.h"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "estimator/conventions.h"

namespace umbra {

DetectStage::DetectStage(const Model& model, DetectionOptions options)
    : grid_(model.transport.grid),
      kept_texels_(model.transport.kept_texels),
      options_(std::move(options)),
      bonferroni_z_(DetectionThreshold(static_cast<int>(kept_texels_.size()), options_.false_alarm)) {}

std::vector<Blob> DetectStage::Detect(const Eigen::VectorXd& value, const Eigen::VectorXd& variance,
                                      double threshold_z) const {
  // DetectBlobs thresholds at its Bonferroni z; scaling the variance by
  // (threshold / bonferroni)^2 moves that cut to |z| = threshold exactly, and
  // the blobs' z are scaled back. Centroids weigh |z| alike: unchanged.
  if (!(threshold_z > 0) || !std::isfinite(threshold_z) || !(bonferroni_z_ > 0) || !std::isfinite(bonferroni_z_))
    return DetectBlobs(grid_, kept_texels_, value, variance, options_);
  const double ratio = threshold_z / bonferroni_z_;
  std::vector<Blob> blobs = DetectBlobs(grid_, kept_texels_, value, variance * (ratio * ratio), options_);
  for (Blob& b : blobs) {
    b.score *= ratio;
    b.sum_z *= ratio;
  }
  return blobs;
}

void DetectStage::Localise(Blob* blob, const Eigen::VectorXd& value, const Eigen::VectorXd& variance,
                           double radius_deg, double min_z) const {
  const auto n = static_cast<Eigen::Index>(kept_texels_.size());
  if (value.size() != n || variance.size() != n || blob->sign == 0) return;
  const double cos_radius = std::cos(radius_deg * kPi / 180);
  const Eigen::Vector3d centre =
      AnglesToDirection((90 - blob->elevation_deg) * kPi / 180, blob->azimuth_deg * kPi / 180);
  std::vector<std::pair<Eigen::Index, double>> near;  // (texel, |z|) of the blob's sign
  double peak = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double v = variance[i];
    if (!(v > 0) || !std::isfinite(v) || !std::isfinite(value[i])) continue;
    const double z = value[i] / std::sqrt(v);
    if (z * blob->sign <= 0) continue;
    const int texel = kept_texels_[static_cast<size_t>(i)];
    if (grid_.CenterDirection(texel / grid_.width, texel % grid_.width).dot(centre) < cos_radius) continue;
    near.emplace_back(i, std::abs(z));
    peak = std::max(peak, std::abs(z));
  }
  if (!(peak >= min_z)) return;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (const auto& [i, z] : near) {
    if (z < 0.5 * peak) continue;
    const int texel = kept_texels_[static_cast<size_t>(i)];
    const int row = texel / grid_.width;
    sum += z * grid_.SolidAngle(row) * grid_.CenterDirection(row, texel % grid_.width);
  }
  if (!(sum.norm() > 0)) return;
  double theta = 0, phi = 0;
  DirectionToAngles(sum.normalized(), &theta, &phi);
  blob->elevation_deg = 90 - theta * 180 / kPi;
  blob->azimuth_deg = phi * 180 / kPi;
  if (blob->azimuth_deg >= 360) blob->azimuth_deg = 0;
}

std::vector<Blob> DetectStage::Confirmed(std::vector<Blob> found, const Eigen::VectorXd& value,
                                         const Eigen::VectorXd& variance, double threshold_z, double within_deg) const {
  const auto n = static_cast<Eigen::Index>(kept_texels_.size());
  if (found.empty()) return found;
  if (value.size() != n || variance.size() != n) return {};
  const double cos_within = std::cos(within_deg * kPi / 180);
  // The other map's significant texels: direction and sign.
  std::vector<std::pair<Eigen::Vector3d, int>> significant;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double v = variance[i];
    if (!(v > 0) || !std::isfinite(v) || !std::isfinite(value[i])) continue;
    const double z = value[i] / std::sqrt(v);
    if (std::abs(z) < threshold_z) continue;
    const int texel = kept_texels_[static_cast<size_t>(i)];
    significant.emplace_back(grid_.CenterDirection(texel / grid_.width, texel % grid_.width), z > 0 ? 1 : -1);
  }
  found.erase(std::remove_if(found.begin(), found.end(),
                             [&](const Blob& b) {
                               const Eigen::Vector3d c =
                                   AnglesToDirection((90 - b.elevation_deg) * kPi / 180, b.azimuth_deg * kPi / 180);
                               for (const auto& [d, sign] : significant)
                                 if (sign == b.sign && d.dot(c) >= cos_within) return false;
                               return true;
                             }),
              found.end());
  return found;
}

namespace {
bool HasNear(const std::vector<Blob>& blobs, size_t count, const Blob& b, double within_deg) {
  for (size_t i = 0; i < count; ++i)
    if (blobs[i].sign == b.sign &&
        AngularDistanceDeg(blobs[i].azimuth_deg, blobs[i].elevation_deg, b.azimuth_deg, b.elevation_deg) <= within_deg)
      return true;
  return false;
}
}  // namespace

std::vector<Blob> MergeScales(std::vector<Blob> fine, const std::vector<Blob>& coarse, double within_deg) {
  const size_t n = fine.size();
  for (const Blob& c : coarse)
    if (!HasNear(fine, n, c, within_deg)) fine.push_back(c);
  return fine;
}

}  // namespace umbra
