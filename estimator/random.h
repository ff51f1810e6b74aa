// Small, reproducible random numbers for the Monte Carlo renderer and the
// sensor model: a counter-seeded xoshiro256** stream per (seed, stream id),
// so that results depend on the seed and the pixel, never on which thread
// drew them, and on no standard-library distribution (whose algorithms
// differ between implementations). Header-only; a Random object is not
// thread-safe (give each pixel / task its own).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace umbra {

// splitmix64 (Steele, Lea, Flood 2014): a bijective mixer used to seed.
inline std::uint64_t MixBits64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

// xoshiro256** (Blackman, Vigna 2018).
class Random {
 public:
  // `domain` separates unrelated users of the same (seed, stream) pair
  // (e.g. the renderer and the sensor), so their streams never coincide.
  Random(std::uint64_t seed, std::uint64_t stream, std::uint64_t domain = 0) {
    std::uint64_t x = MixBits64(MixBits64(seed) ^ MixBits64(stream * 0xD1B54A32D192ED03ull + domain));
    for (auto& s : s_) s = x = MixBits64(x);
  }
  std::uint64_t Next() {
    const std::uint64_t result = Rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return result;
  }
  // Uniform in [0, 1), 53 random bits.
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  // Uniform integer in [0, n), n >= 1.
  int Below(int n) { return std::min(n - 1, static_cast<int>(Uniform() * n)); }
  // Standard normal (Box-Muller; one of the pair is discarded for simplicity).
  double Gaussian() {
    const double u1 = 1.0 - Uniform();  // (0, 1]: log is finite
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }
  // Poisson with the given mean (>= 0). Inversion by sequential search for
  // small means, Hormann's PTRS transformed rejection (1993, "The transformed
  // rejection method for generating Poisson random variables") otherwise.
  double Poisson(double mean) {
    if (!(mean > 0)) return 0;
    if (mean < 10) {
      // P(k) = e^-mean mean^k / k!, accumulated until the CDF passes u.
      const double u = Uniform();
      double p = std::exp(-mean), cdf = p;
      int k = 0;
      while (u > cdf && k < 1000) {
        ++k;
        p *= mean / k;
        cdf += p;
      }
      return k;
    }
    const double slam = std::sqrt(mean), loglam = std::log(mean);
    const double b = 0.931 + 2.53 * slam;
    const double a = -0.059 + 0.02483 * b;
    const double inv_alpha = 1.1239 + 1.1328 / (b - 3.4);
    const double vr = 0.9277 - 3.6224 / (b - 2);
    for (;;) {
      const double u = Uniform() - 0.5;
      const double v = Uniform();
      const double us = 0.5 - std::abs(u);
      const double k = std::floor((2 * a / us + b) * u + mean + 0.43);
      if (us >= 0.07 && v <= vr) return k;
      if (k < 0 || (us < 0.013 && v > us)) continue;
      if (std::log(v) + std::log(inv_alpha) - std::log(a / (us * us) + b) <= -mean + k * loglam - std::lgamma(k + 1))
        return k;
    }
  }

 private:
  static std::uint64_t Rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::uint64_t s_[4];
};

}  // namespace umbra
