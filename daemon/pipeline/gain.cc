#include "daemon/pipeline/gain.h"

#include <algorithm>
#include <cmath>

#include "daemon/pipeline/preprocess.h"

namespace umbra {

GainResult MeasureGain(const Eigen::MatrixXf& y, const Eigen::MatrixXf& reference,
                       const std::vector<std::uint8_t>& valid, const GainOptions& options) {
  GainResult r;
  const Eigen::VectorXf ly = Luminance(y), lr = Luminance(reference);
  const float floor = 0.02f * lr.maxCoeff();
  std::vector<float> ratios;
  ratios.reserve(ly.size());
  for (Eigen::Index i = 0; i < ly.size(); ++i)
    if (valid[i] && lr[i] > floor) ratios.push_back(ly[i] / lr[i]);
  if (ratios.size() > 10) {
    std::nth_element(ratios.begin(), ratios.begin() + ratios.size() / 2, ratios.end());
    r.gain = ratios[ratios.size() / 2];
  }
  r.rebaseline = !std::isfinite(r.gain) || std::fabs(r.gain - 1) > options.rebaseline_fraction;
  r.applied = options.compensate ? static_cast<float>(r.gain) : 1.0f;
  return r;
}

}  // namespace umbra
