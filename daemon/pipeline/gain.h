// Stage 3 of the per-frame walk (daemon/pipeline.h): the frame's global gain
// against its reference, g = median(y / y_ref) in luminance over pixels
// valid in both and brighter than 2% of the reference's peak (at least 11
// such pixels, else g = 1). The solve compares y with g y_ref, so slow
// global drift and exposure changes cancel; |g - 1| above
// rebaseline_fraction (or a non-finite g) is a global light jump (lights
// switched): the pipeline ends open events and rebuilds the reference
// (Motion's lightswitch_percent). Pure functions, thread-safe.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace umbra {

struct GainOptions {
  bool compensate = true;            // compare with g y_ref (false: with y_ref)
  double rebaseline_fraction = 0.25;  // > 0
};

struct GainResult {
  double gain = 1;          // fitted g
  bool rebaseline = false;  // a global light jump
  float applied = 1;        // the factor the solve applies to y_ref (g, or 1 without compensation)
};

// y, reference: [kept_pixels x C]; valid: [kept_pixels], usable in both.
GainResult MeasureGain(const Eigen::MatrixXf& y, const Eigen::MatrixXf& reference,
                       const std::vector<std::uint8_t>& valid, const GainOptions& options);

}  // namespace umbra
