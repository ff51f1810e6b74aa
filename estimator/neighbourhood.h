// Sums over each pixel's 3x3 neighbourhood of an image, for the pooled
// per-pixel statistics of the detector's noise model (tail factors, the
// robust clip's offset): several nearby pixels' samples make one estimate.
// Images are row-major [width x height]; the window is cut at the border.
// Thread-safe (no state).
#pragma once

#include <vector>

namespace umbra {

// value_sum[p] = sum of value over p's window, weight_sum[p] likewise for
// weight. value and weight must both hold width * height entries (else the
// outputs are left empty).
void BoxSum3x3(const std::vector<double>& value, const std::vector<double>& weight, int width, int height,
               std::vector<double>* value_sum, std::vector<double>* weight_sum);

}  // namespace umbra
