// The detection threshold measured on maps known to hold no change, for noise
// that the Gaussian, independent-texel model behind DetectionThreshold does
// not describe (heavy tails, correlations between texels, a mis-scaled
// variance). Each null map contributes its maximum |z|; the threshold is the
// value that this per-map maximum exceeds with the configured per-map
// false-alarm rate.
//
// Threshold in use, by the number n of maxima collected:
//   n * false_alarm >= empirical_exceedances: the empirical quantile (the
//     midpoint between the order statistics around rank false_alarm * n);
//   n >= min_fit_samples: an extreme-value fit of the maxima by L-moments
//     (Hosking, Wallis, Wood 1985): a generalised extreme value distribution
//     whose shape k comes from the L-skewness, limited to k <= 0 (Gumbel,
//     k = 0: scale = l2 / ln 2, location = l1 - 0.5772 scale, or heavier,
//     Frechet-like, for heavy-tailed noise, whose maxima a Gumbel fit puts
//     5x too often above its 1e-3 quantile); its 1 - false_alarm quantile
//     location + scale (1 - (-ln(1 - false_alarm))^k) / k;
//   else the Bonferroni-Gaussian threshold DetectionThreshold(kept_texels,
//     false_alarm).
// Never below the Bonferroni-Gaussian threshold by more than
// max_below_bonferroni (z units): a few lucky null maps must not make the
// detector trigger-happy.
//
// Null maps at start-up: leave-one-out over the K reference frames. Frame k
// against the mean of the other K - 1 has noise variance var (1 + 1/(K-1)) =
// var K / (K - 1); a live frame against the K-frame mean has var (K + 1) / K.
// LeaveOneOutDifferences scales each difference by sqrt((K - 1)(K + 1)) / K
// so that its variance is the live one and the caller's z (normalised by the
// live variance) has the live distribution. Later event-free frames are
// added as they are.
//
// Cost: adding a maximum is O(n) (a sorted insertion), the refit on the next
// Threshold() O(n); a lookup without a new maximum is a cached read.
// Thread-safety: not safe for concurrent use (Threshold caches its result).
// Per-frame calls never throw; the constructor throws std::invalid_argument
// on bad options.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace umbra {

struct NullCalibrationOptions {
  double false_alarm = 1e-3;          // per-map probability that a null map's max |z| reaches the threshold, (0, 1)
  int min_fit_samples = 20;           // fewer maxima: the Bonferroni-Gaussian threshold, >= 2
  double empirical_exceedances = 10;  // the empirical quantile once samples * false_alarm reaches this, >= 1
  double max_below_bonferroni = 0.5;  // lower limit: Bonferroni-Gaussian threshold minus this, z units, >= 0
  int capacity = 200000;              // newest maxima kept, >= min_fit_samples
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

// frames: [pixels x K], K >= 2. Column k: (y_k - mean_{j != k} y_j)
// sqrt((K - 1)(K + 1)) / K, a null differential frame with the variance of a
// live one, after each frame is divided by gains[k] when gains is given
// (PixelNoise::reference_gains(): without it a flicker between the
// reference frames would make every null map an event). K < 2 or gains of
// another size than K: an empty matrix. Non-finite inputs propagate (the
// solve excludes those pixels).
Eigen::MatrixXf LeaveOneOutDifferences(const Eigen::Ref<const Eigen::MatrixXf>& frames,
                                       const std::vector<double>& gains = {});
// The scale above for K reference frames: sqrt((K - 1)(K + 1)) / K.
double LeaveOneOutScale(int reference_frames);

// The per-texel empirical null of the daemon's calibration stage
// (daemon/pipeline/calibrate.h): each texel's mean of z over null maps and
// one sd about those means, which then standardise live maps.
struct EmpiricalNullOptions {
  bool enabled = true;      // `detection.empirical_null`
  int min_maps = 50;        // null maps before Standardise() applies, >= 2
  int window = 500;         // `detection.empirical_null_window`: the forgetting's memory in maps, >= min_maps
  double prior_maps = 10;   // pseudo-maps of no offset in each texel's mean, >= 0
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

class NullCalibrator {
 public:
  enum class Method { kBonferroni, kGumbel /* the extreme-value fit */, kEmpirical };

  // kept_texels: texels per map (for the Bonferroni-Gaussian threshold). Throws
  // std::invalid_argument if options fail Check().
  explicit NullCalibrator(int kept_texels, NullCalibrationOptions options = {});
  // One null map's max |z|. Non-finite or negative values are ignored
  // (counted in ignored()). The oldest is dropped past capacity.
  void AddMaximum(double max_abs_z);
  // The max |z| over the finite entries of a null map's z-scores; a map
  // without a finite entry is ignored (counted in ignored()).
  void AddScores(const Eigen::VectorXd& z);
  void Reset();

  double Threshold() const;           // the threshold in use, z units, finite
  Method method() const;              // how Threshold() was obtained
  double BonferroniThreshold() const { return bonferroni_; }
  // Fraction of the collected maxima at or above Threshold(): the measured
  // per-map false-alarm rate of the threshold on the null maps (0 without samples).
  double MeasuredRate() const;
  int samples() const { return static_cast<int>(maxima_.size()); }
  int ignored() const { return ignored_; }
  double gumbel_location() const;  // of the last fit (0 before one)
  double gumbel_scale() const;
  double gev_shape() const;  // k of the last fit: 0 = Gumbel, < 0 heavier tail
  const NullCalibrationOptions& options() const { return options_; }

 private:
  void Update() const;

  NullCalibrationOptions options_;
  double bonferroni_;
  std::vector<double> maxima_;  // ring buffer once at capacity
  std::vector<double> sorted_;  // the same values, ascending
  size_t next_ = 0;
  int ignored_ = 0;
  mutable bool valid_ = false;
  mutable double threshold_ = 0, location_ = 0, scale_ = 0, shape_ = 0;
  mutable Method method_ = Method::kBonferroni;
};

const char* NullCalibrationMethodName(NullCalibrator::Method method);  // "bonferroni", "gumbel", "empirical"

}  // namespace umbra
