// A synthetic scene whose noise is not var = a y + b, shared by the tests of
// the detector's statistics (estimator/ and daemon/pipeline/): a side x side
// image on SmallLambertianModel (8 x 16 env, 4 kept rows: 64 texels), the
// left third in shadow (dim, with sqrt(6) times the noise sigma: 6x the
// variance, as Monte Carlo light sampling gives shadows), heavy-tailed noise
// (a Gaussian scale mixture, kurtosis 5.46) and a 3% global flicker per
// frame. Header-only, test use only.
#pragma once

#include <cmath>
#include <cstdint>

#include <Eigen/Core>

#include "estimator/random.h"
#include "tests/estimator/small_model.h"

namespace umbra::testing {

struct ShadowWorld {
  Model model;
  Eigen::VectorXd scene, sigma;  // [pixels] noise-free value and noise sigma, linear image units
};

inline ShadowWorld MakeShadowWorld(int side) {
  ShadowWorld w{SmallLambertianModel(EnvGrid{8, 16}, 4, side, side, 8), {}, {}};
  const int m = w.model.kept_pixels();
  Random rng(1, 1);
  w.scene.resize(m);
  w.sigma.resize(m);
  for (int i = 0; i < m; ++i) {
    const bool shadow = (i % side) < side / 3;
    w.scene[i] = shadow ? 0.1 + 0.1 * rng.Uniform() : 0.3 + 0.5 * rng.Uniform();
    w.sigma[i] = 0.004 * (shadow ? std::sqrt(6.0) : 1.0);
  }
  return w;
}

// N(0, 1) with probability 0.95, N(0, 2.5^2) with 0.05, rescaled to unit variance: kurtosis 5.46.
inline double HeavyNoise(Random* rng) {
  const double s = rng->Uniform() < 0.05 ? 2.5 : 1.0;
  return s * rng->Gaussian() / std::sqrt(0.95 + 0.05 * 6.25);
}

// Frame `index`: gain g (1 +- 3% flicker) times (scene + change + noise); deterministic in index.
inline Eigen::VectorXf ShadowWorldFrame(const ShadowWorld& w, std::uint64_t index,
                                        const Eigen::VectorXd* change = nullptr) {
  Random rng(index, 2);
  const double gain = 1.0 + 0.03 * std::sin(2.1 * static_cast<double>(index));
  Eigen::VectorXf y(w.scene.size());
  for (Eigen::Index i = 0; i < y.size(); ++i) {
    const double clean = w.scene[i] + (change ? (*change)[i] : 0.0);
    y[i] = static_cast<float>(gain * (clean + w.sigma[i] * HeavyNoise(&rng)));
  }
  return y;
}

}  // namespace umbra::testing
