// From differential maps to events (docs/MODEL.md "Solves"): per-pixel camera
// noise, its propagation through the solve to a per-texel variance, temporal
// integration of consecutive maps, detection of significant blobs on the
// sphere at a set false-alarm rate, and event tracking with new/update/end
// semantics and stable ids.
//
// Units: pixel values and variances in the model image's linear unit (and its
// square); texel values in the env map's unit (conventions.h); angles in
// degrees; azimuth in [0, 360) from +X towards +Y, elevation = 90 - polar
// angle (+90 = zenith). Signs: negative = light blocked since the reference.
//
// Safety contract: no function here returns NaN. Non-finite inputs and zero,
// negative or non-finite variances make the affected texels "not detectable"
// (variance +infinity, z = 0), never a crash. Per-frame functions do not
// throw; constructors throw std::invalid_argument on bad options or an
// unusable model (setup failures).
//
// Thread-safety: the classes hold no globals; an object is not safe for
// concurrent use (PixelNoiseModel caches its fit in const calls), except
// TexelNoise::Variance, which is const and may be called concurrently.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCore>

#include "estimator/bf16_matrix.h"
#include "estimator/equirect.h"
#include "estimator/model.h"

namespace umbra {

// Per-pixel noise of camera frames: var(y_i) ~ a * mean_i + b (shot + read
// noise), fitted robustly from per-pixel temporal statistics of a static
// scene, so that a few noisy (hot, flickering) pixels do not dominate.
//
// Fit: pixels with >= 2 valid frames are sorted by mean into up to 32
// equal-count bins; per bin the median mean and the median of the per-pixel
// sample variances (each corrected for the median bias of a chi-square with
// its own number of degrees of freedom) form one point; a, b >= 0 come from
// least squares on those points weighted by count / variance^2 (the variance
// of a median of sample variances). When the bins do not spread in mean (a
// flat scene) the slope is not identifiable: a = 0, b = median variance.
// For noise that varies across the image beyond a y + b, or frames with a
// global flicker, estimator/pixel_noise.h estimates a variance per pixel.
class PixelNoiseModel {
 public:
  explicit PixelNoiseModel(int pixels);
  void Reset();
  // Adds one frame, y: [pixels] linear values. valid: [pixels] (0 = skip this
  // pixel in this frame, e.g. saturated) or empty (all valid). Non-finite
  // values are skipped. A frame of the wrong size is rejected (counted in
  // rejected_frames(), nothing else changes). Welford's update per pixel.
  void Add(const Eigen::Ref<const Eigen::VectorXf>& y, const std::vector<std::uint8_t>& valid);
  int frames() const;           // accepted frames
  int rejected_frames() const;  // frames of the wrong size
  int pixels() const;
  // True when the fit has data: >= 2 frames and at least one pixel with >= 2
  // valid samples.
  bool fitted() const;
  // Per-pixel variance a * mean_i + b, floored at 1e-3 times the variance at
  // the median mean (and at 1e-30). Without a fit: +infinity everywhere
  // (nothing is detectable until the noise is known).
  Eigen::VectorXd Variance() const;
  double slope() const;   // a (variance per unit mean), 0 without a fit
  double offset() const;  // b (variance at zero mean), 0 without a fit
  const Eigen::VectorXd& mean() const;  // [pixels] temporal mean (0 where no valid sample)
  const Eigen::VectorXi& counts() const;  // [pixels] valid samples per pixel

 private:
  void FitIfNeeded() const;

  int pixels_;
  int frames_ = 0;
  int rejected_ = 0;
  Eigen::VectorXi count_;
  Eigen::VectorXd mean_;
  Eigen::VectorXd m2_;  // Welford's sum of squared deviations
  mutable bool fit_valid_ = false;  // cache: cleared by Add / Reset
  mutable bool fitted_ = false;
  mutable double slope_ = 0, offset_ = 0;
};

// Propagates pixel variances through the differential solve dx = G dy,
// G = B^-1 A^T (W = I): Var(dx_n) = sum_i G_ni^2 var_i for
// independent pixel noise. G∘G is formed once at construction from the
// model's factor (triangular solves on blocks of A's rows, in parallel) and
// kept as bfloat16 (estimator/bf16_matrix.h): [kept_texels x kept_pixels],
// 2 N M bytes (35.7 MB at 1088 x 16384, half of A). Each entry is within
// 2^-8 of its float value, and a variance is a sum of non-negative terms, so
// Variance() is within 0.39 % of the float product (a sigma within 0.2 %).
// Construction time and memory are logged on the "estimator" logger if one
// is registered.
//
// For dy = y_t - y_ref: Variance(var_pixel) is the part that is independent
// between frames, Variance(var_ref) (var_pixel / K for a reference averaged
// over K frames) the part shared by all frames (TemporalFilter's var_common).
// Variance() is linear, so the second is the first scaled (what
// ReferenceStage::TexelVariances does). Pixels excluded per frame by the
// solve are not accounted for (a small change of G).
class TexelNoise {
 public:
  // channel: which transport channel's A and factor. Throws
  // std::invalid_argument if the model has no such channel or its sizes
  // disagree.
  explicit TexelNoise(const Model& model, int channel = 0);
  // One formed before ([kept_texels x kept_pixels], e.g. read from a cache).
  TexelNoise(Bf16Matrix gain_squared, double seconds)
      : gain_squared_(std::make_shared<const Bf16Matrix>(std::move(gain_squared))), seconds_(seconds) {}
  // One held by others too (cameras of one model share it: it is never modified).
  TexelNoise(std::shared_ptr<const Bf16Matrix> gain_squared, double seconds)
      : gain_squared_(std::move(gain_squared)), seconds_(seconds) {}
  const Bf16Matrix& gain_squared() const { return *gain_squared_; }
  const std::shared_ptr<const Bf16Matrix>& shared_gain_squared() const { return gain_squared_; }
  // The same for the map S dx (S: [kept_texels x kept_texels], e.g.
  // SphereSmoothing): (S G)∘(S G), so Variance() is exactly the diagonal of
  // S Cov(dx) S^T, correlations between texels included.
  TexelNoise(const Model& model, const Eigen::SparseMatrix<double>& smoothing, int channel = 0);
  // pixel_variance: [kept_pixels]. Returns [kept_texels]. Texels that a
  // non-finite or negative pixel variance reaches (or any texel, if the size
  // is wrong) get +infinity.
  Eigen::VectorXd Variance(const Eigen::VectorXd& pixel_variance) const;
  std::size_t bytes() const;
  double build_seconds() const { return seconds_; }
  int texels() const { return static_cast<int>(gain_squared_->rows()); }
  int pixels() const { return static_cast<int>(gain_squared_->cols()); }

 private:
  std::shared_ptr<const Bf16Matrix> gain_squared_;  // never null
  double seconds_ = 0;
};

// A Gaussian smoothing operator over the kept texels of an env grid: row n
// holds exp(-a^2 / (2 sigma^2)) times the solid angle of texel m for every
// kept texel m within cut_sigmas sigma (a the angle between texel centres),
// normalised to sum 1. Applied to a differential map before thresholding it
// is a matched filter for lobes a few sigma wide (a person at a few metres
// spans about 10 x 35 degrees): noise averages out across the lobe while
// the lobe stays. sigma_deg <= 0 gives the identity.
Eigen::SparseMatrix<double> SphereSmoothing(const EnvGrid& grid, const std::vector<int>& kept_texels,
                                            double sigma_deg, double cut_sigmas = 3);

// The same operator, applied to a map by the grid's symmetry: its weight
// between two texels depends only on their rows and the difference of their
// columns, so each row of the result is a sum of whole grid rows of the map
// (zero at texels not kept), shifted and weighted, which vectorises, where
// the sparse product gathers one entry at a time (the coarse scale's 20 deg
// at the demo size: 300 000 entries per map). Matrix() is SphereSmoothing's
// matrix, built from the same weights and cut, so the noise propagated
// through that matrix is the one of the maps Apply() makes (equal to
// rounding).
class SphereSmoother {
 public:
  // sigma_deg <= 0: the identity.
  SphereSmoother(const EnvGrid& grid, const std::vector<int>& kept_texels, double sigma_deg, double cut_sigmas = 3);
  // x: one value per kept texel. A wrong size gives NaN everywhere.
  Eigen::VectorXd Apply(const Eigen::VectorXd& x) const;
  Eigen::SparseMatrix<double> Matrix() const;

 private:
  struct Tap {
    int row;       // grid row of the map's texels
    int shift;     // their column minus the result's, mod width, in [0, width)
    double weight; // exp(-a^2 / (2 sigma^2)) times the row's solid angle
  };
  int width_ = 0, height_ = 0;
  bool identity_ = true;
  std::vector<int> kept_;            // grid texel of each kept texel
  std::vector<int> kept_of_texel_;   // kept index of each grid texel, -1 if not kept
  std::vector<int> rows_;            // grid rows holding kept texels, ascending
  std::vector<std::vector<Tap>> taps_;  // per grid row: its taps onto rows_
  Eigen::VectorXd inv_total_;        // per kept texel: 1 / its row's weight over kept texels
};

struct FilterOptions {
  enum class Kind { kNone, kMean, kKalman } kind = Kind::kKalman;
  int window = 8;                 // kMean: frames in the sliding mean, >= 1
  double process_noise = 0.05;    // kKalman: random-walk variance per frame, as a fraction of the per-frame observation variance, > 0
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

// Temporal integration of consecutive differential maps. Observations: dx_t
// with per-texel variance var_frame (independent between frames) plus
// var_common (shared by all frames, e.g. the reference frame's own noise,
// which does not average out).
//
// kNone passes the latest map through. kMean averages the last `window`
// valid observations per texel. kKalman is a per-texel scalar Kalman filter
// for a random-walk state (process variance process_noise * var_frame per
// frame): its gain tracks the observation variances, settling at
// K = p / (1 + p), p = (f + sqrt(f^2 + 4 f)) / 2 for f = process_noise.
//
// variance() is the actual variance of mean() as a linear function of the
// observations' noise, the quantity that sets the false-alarm rate under "no
// change": sum_k w_k^2 var_frame_k + var_common (each estimate is a weighted
// average with weights summing to 1, so common noise passes through whole).
// For the Kalman filter this is below its internal posterior P (at steady
// state K R / (2 - K) against K R) because the true state of a static scene
// does not random-walk.
//
// Per texel, an observation with a non-finite value or a non-finite or
// non-positive var_frame is missing: kNone then has no estimate; kMean
// averages the valid observations left in its window; kKalman keeps its
// estimate (its internal uncertainty grows). A texel without an estimate has
// mean 0 and variance +infinity. var_common may be empty (zero); a
// non-finite or negative entry makes that texel's variance +infinity. A dx
// of a new size resets the filter; var_frame / var_common of another size
// than dx drop the frame (counted in dropped_frames()).
class TemporalFilter {
 public:
  // Throws std::invalid_argument if options fail Check().
  explicit TemporalFilter(FilterOptions options = {});
  void Reset();
  void Update(const Eigen::VectorXd& dx, const Eigen::VectorXd& var_frame, const Eigen::VectorXd& var_common);
  const Eigen::VectorXd& mean() const;      // filtered map
  Eigen::VectorXd variance() const;          // its per-texel variance, including var_common
  // Delay the filter adds to a step change, in frames (the mean delay of its
  // impulse response): kNone 0; kMean (window - 1) / 2; kKalman from the
  // steady-state gain, (1 - K) / K.
  double latency_frames() const;
  // Kalman steady-state gain for the options (1 for kNone, 1 / window for kMean).
  double steady_state_gain() const;
  int frames() const { return frames_; }                  // frames taken
  int dropped_frames() const { return dropped_; }         // frames refused for a size mismatch, since construction
  const FilterOptions& options() const { return options_; }

 private:
  FilterOptions options_;
  int frames_ = 0;
  int dropped_ = 0;
  Eigen::VectorXd mean_;
  Eigen::VectorXd output_variance_;  // independent part of variance()
  Eigen::VectorXd common_;
  // kKalman: model posterior variance P per texel and the last valid
  // observation variance (scales the process noise while observations are missing).
  Eigen::VectorXd posterior_;
  Eigen::VectorXd last_r_;
  // kMean: ring buffer of the last `window` observations (missing: weight 0).
  std::vector<Eigen::VectorXd> ring_value_, ring_variance_, ring_weight_;
  int ring_next_ = 0, ring_size_ = 0;
};

struct Blob {
  double azimuth_deg = 0, elevation_deg = 0;  // weighted centroid (|z| * solid angle weights, averaged as unit vectors -> wraps correctly), azimuth in [0, 360), elevation = 90 - polar angle
  double extent_deg = 0;                      // angular diameter: 2 * max angle from centroid to a member texel centre, at least the texel size (180 / H)
  int sign = 0;                                // -1 light blocked, +1 revealed
  double score = 0;                            // peak |z|
  double sum_z = 0;                            // sum of z over members (signed, same sign as `sign`)
  int texels = 0;
  double solid_angle_sr = 0;                   // sum of member texels' solid angles
  int peak_texel = -1;                         // env texel index (row * W + col) of the peak
  double scale_deg = 0;                        // sigma of the matched filter of the map it was found in (0: not set)
  // A near occluder (estimator/near_field.h): its position on the ground and
  // horizontal distance from the origin, metres, and the log likelihood
  // ratio of the near explanation against the best distant one. The
  // direction fields then hold the position's azimuth and the occluder's
  // mid-height elevation seen from the origin.
  bool near = false;
  double x_m = 0, y_m = 0, distance_m = 0, near_log_lr = 0;
};

struct DetectionOptions {
  double false_alarm = 1e-3;    // per-frame probability that pure noise yields any detection (Bonferroni over kept texels, two-sided Gaussian), in (0, 1)
  int min_texels = 1;           // smaller blobs are dropped, >= 1
  bool eight_connected = true;  // neighbours incl. diagonals; azimuth wraps; across the pole texels in the same row's opposite half are neighbours
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

// z threshold: P(|Z| >= t) = false_alarm / kept_texels for a standard normal
// Z. kept_texels < 1 counts as 1; false_alarm >= 1 gives 0; false_alarm <= 0
// or NaN gives +infinity (nothing is ever detected).
double DetectionThreshold(int kept_texels, double false_alarm);
// z = value / sqrt(variance) per kept texel; 0 where value is non-finite or
// variance is not a positive finite number.
Eigen::VectorXd ZScores(const Eigen::VectorXd& value, const Eigen::VectorXd& variance);
// z = value / sqrt(variance) on kept texels; blobs of same-sign texels above
// threshold (|z| >= DetectionThreshold(kept_texels.size(), false_alarm)),
// sorted by score descending. value, variance: [kept_texels] (a size mismatch
// returns no blob); kept_texels: env texel indices into `grid` (entries out of
// range are ignored). Bad options do not throw: false_alarm outside (0, 1)
// as in DetectionThreshold, min_texels < 1 counts as 1.
std::vector<Blob> DetectBlobs(const EnvGrid& grid, const std::vector<int>& kept_texels,
                              const Eigen::VectorXd& value, const Eigen::VectorXd& variance, const DetectionOptions& options);

struct TrackerOptions {
  int min_frames = 3;    // consecutive matched frames before an event starts, >= 1
  int event_gap = 5;     // consecutive frames without a match that end an event, >= 1
  double gate_deg = 25;  // largest centroid move between matched frames, degrees, > 0
  // Two near blobs (Blob::near) also match when their ground positions are
  // within this many metres (a person walking past moves more degrees than
  // metres when close), > 0.
  double near_gate_m = 1.0;
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

struct TrackEvent {
  enum class Type { kStart, kUpdate, kEnd } type = Type::kStart;
  long id = 0;
  Blob blob;                    // current (kEnd: last seen)
  long frame = 0;               // of this event
  double time_s = 0;
  long start_frame = 0;         // first frame the blob was seen (the candidate's first frame, before kStart)
  double start_time_s = 0;
  double duration_s = 0;        // last seen - start (kStart/kUpdate: this frame - start)
  long last_frame = 0;          // last frame with a matching blob
  double peak_score = 0;
  Blob peak_blob;
};
const char* TrackEventTypeName(TrackEvent::Type type);  // "start", "update", "end"

// Events with new/update/end semantics and stable, increasing ids: a
// candidate becomes an event (kStart) after min_frames consecutive frames
// with a matching blob (same sign, centroid within gate_deg of the track's
// last position; near blobs also within near_gate_m on the ground), emits kUpdate on each further matched frame, ends (kEnd)
// after event_gap consecutive frames without a match. Greedy matching by
// angular distance over all (track, blob) pairs, one blob per track; blobs
// left over start candidates. Frames are counted in calls to Update. Only
// started events consume ids: first id = first_id, then +1 per event.
// Blobs with non-finite centroids or sign 0 are ignored; a non-finite time_s
// is replaced by the last finite one. Within one call the events come as:
// every kEnd, then kUpdate, then kStart, each in id order.
class EventTracker {
 public:
  // Throws std::invalid_argument if options fail Check().
  explicit EventTracker(TrackerOptions options = {}, long first_id = 1);
  std::vector<TrackEvent> Update(long frame, double time_s, const std::vector<Blob>& blobs);
  std::vector<TrackEvent> EndAll(long frame, double time_s);  // shutdown / rebaseline: kEnd for every open event; candidates dropped
  bool active() const;  // any started event open
  long next_id() const;
  int open_events() const;  // started events not yet ended
  int candidates() const;   // tracks not yet started

 private:
  struct Track {
    bool started = false;
    long id = 0;
    int sign = 0;
    Blob last;
    long start_frame = 0, last_frame = 0;
    double start_time = 0, last_time = 0;
    int hits = 0, misses = 0;
    long order = 0;  // creation order, for deterministic ties
    double peak_score = 0;
    Blob peak_blob;
  };
  TrackEvent MakeEvent(const Track& track, TrackEvent::Type type, long frame, double time_s) const;
  double SafeTime(double time_s);

  TrackerOptions options_;
  long next_id_;
  long next_order_ = 0;
  double last_time_ = 0;
  std::vector<Track> tracks_;
};

// Great-circle angle between two (azimuth, elevation) directions, degrees in
// [0, 180]; +infinity if any input is non-finite.
double AngularDistanceDeg(double az1, double el1, double az2, double el2);

}  // namespace umbra
