// Near-field occluders: a person standing a few metres from the watched
// object is not at infinity. Each surface point sees them in its own
// direction (parallax), so the distant-light map spreads their shadow over
// several lobes. This model predicts the change an upright capsule standing
// on the ground at (x, y) causes in every kept pixel, and fits (x, y) to a
// differential frame (docs/NEAR_FIELD.md).
//
// The model, per kept pixel i with the transport's own footprint points p_k
// (the same per-pixel random streams as BuildTransport, so the points are
// the ones A integrated over) and the environment behind the reference x:
//
//   dy_i(c) = - 1/K sum_k sum_n A(i, n) x(n) f_k(n; c)
//
// f_k(n; c) is the fraction of texel n's solid angle the capsule blocks as
// seen from p_k: the capsule's silhouette from p_k is taken as the box of
// azimuths within asin(R / d) of the direction to its axis (d: horizontal
// distance) and of elevations from its foot to its top (the top cap's
// highest point), intersected with the texel in (phi, cos theta), which is
// exact in solid angle for such a box. Assumptions: the ground is z =
// ground_z, the capsule is upright and outside the camera's view, it is
// black (its own reflected light is not modelled), and A's light from
// texel n reaches pixel i through the footprint points as the direct term
// does (interreflections in A are scaled by the same fraction).
//
// Distances and azimuths are measured from the world origin (where the
// watched object stands), azimuth as in estimator/conventions.h (from +X
// towards +Y). Thread-safe after construction (const methods).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/model.h"
#include "estimator/scene.h"

namespace umbra {

struct NearFieldOptions {
  double height_m = 1.75;  // the capsule: a person
  double radius_m = 0.225;
  double ground_z = 0;
  double min_distance_m = 1, max_distance_m = 10;  // search range from the origin
  double search_half_width_deg = 30;               // coarse search: seed azimuth +- this
  double azimuth_step_deg = 4;                     // coarse grid step
  int distance_steps = 10;                         // geometric steps from min to max distance
  // The near capsule's amplitude (1 = black, as predicted) is bounded, so
  // that its angular size, and with it its distance, is measured: a person
  // reflects a little light and the reference's environment is an estimate.
  double min_amplitude = 0.7, max_amplitude = 1.4;
  // The search's fast paths: a copy of A's rows times the environment for
  // the pixels the search's grids and simplex use (every 4th at the demo
  // size: about 19 MB per frame channel), and the distant boxes of the coarse grid
  // scored through the Gram matrix of their texels. false: the direct sums
  // over A's columns (the same predictions and fit up to rounding: the
  // band is float; less memory, 1.6x slower on the demo's fit).
  bool fast_search = true;
  std::vector<std::string> Check() const;          // every violation; empty = fine
};

// One fitted explanation of a differential frame.
struct NearFieldFit {
  bool ok = false;                 // a near position with a positive amplitude was found
  double x_m = 0, y_m = 0;         // capsule position on the ground
  double distance_m = 0;           // horizontal distance from the origin
  double azimuth_deg = 0;          // of the position from the origin, [0, 360)
  double elevation_deg = 0;        // of the capsule's mid-height from the origin
  double width_deg = 0;            // angular width seen from the origin
  double amplitude = 0;            // fitted scale of the predicted change (1 = black capsule, as predicted), bounded
  double z_near = 0;               // sqrt of the chi2 the fitted change removes (<p, W dy> / sqrt(<p, W p>) unbounded)
  // The best distant explanation (a dark box of azimuths and elevations at
  // infinity blocking the same environment, amplitude in (0, max_amplitude]:
  // any transmission): its score and centre.
  double z_distant = 0, distant_azimuth_deg = 0, distant_width_deg = 0, distant_top_deg = 0;
  // log likelihood ratio near vs distant under the Gaussian noise model:
  // (z_near^2 - z_distant^2) / 2.
  double log_likelihood_ratio = 0;
  int evaluations = 0;             // predictions formed
  Eigen::MatrixXf change;          // amplitude * prediction at the best position, [kept_pixels x C]
};

class NearFieldModel {
 public:
  // Traces the footprint points of every kept pixel of `model` in `scene`
  // (the scene the model was built from: the caller checks the hash).
  // Throws std::invalid_argument on bad options or a scene whose model
  // image does not match the model's.
  NearFieldModel(const Model& model, const Scene& scene, NearFieldOptions options = {});

  const NearFieldOptions& options() const { return options_; }
  int kept_pixels() const { return kept_pixels_; }
  int points_per_pixel() const { return points_per_pixel_; }
  // Pixels none of whose footprint points hit a surface (none: every kept pixel sees a surface).
  int pixels_without_points() const { return pixels_without_points_; }

  // The environment behind the reference: [kept_texels x C] (C = the
  // frames' channels), the absolute estimate of the reference frame. Negative
  // values are taken as 0.
  void SetEnvironment(const Eigen::MatrixXd& environment);
  bool has_environment() const { return environment_.size() > 0; }

  // The predicted change of a black capsule at (x, y): [kept_pixels x C].
  // Rows of pixels skipped by `stride` (only every stride-th kept pixel is
  // formed) are 0; `points` > 0 uses only that many footprint points per
  // pixel (the search's cheap passes), 0 all of them.
  Eigen::MatrixXf Predict(double x, double y, int stride = 1, int points = 0) const;
  // The distant counterpart: a black box of azimuths [az - half, az + half]
  // and elevations [0, top] at infinity.
  Eigen::MatrixXf PredictDistant(double azimuth_deg, double half_width_deg, double top_deg, int stride = 1) const;

  // Fits a differential frame dy [kept_pixels x C] with per-pixel inverse
  // variances w [kept_pixels] (0 = pixel not used): coarse grid over the
  // ground around seed_azimuth_deg, then a simplex refinement; the same
  // for the distant box. Needs SetEnvironment (else !ok).
  // gain_direction (may be null): the reference frame [kept_pixels x C]
  // when dy = y - g y_ref with a fitted gain g. An occluder that dims every
  // pixel is then partly taken out of dy by g, so both explanations are
  // fitted with a free multiple of y_ref beside them (profiled out); the
  // returned change includes that multiple.
  NearFieldFit Fit(const Eigen::MatrixXf& dy, const Eigen::VectorXd& w, double seed_azimuth_deg,
                   const Eigen::MatrixXf* gain_direction = nullptr) const;

 private:
  struct Score {
    double z = 0, amplitude = 0;
    double gain = 0;  // the multiple of the gain direction profiled out, per unit amplitude
  };
  // The fit of dy by a p with the amplitude a in [min_amplitude, max_amplitude].
  Score ScoreOf(const Eigen::MatrixXf& p, const Eigen::MatrixXf& dy, const Eigen::VectorXd& w, int stride,
                double min_amplitude, double max_amplitude, const Eigen::MatrixXf* r) const;
  // Adds sum_n A(pixel, n) x(n) f(n) for the box of azimuths phi0 +- half and cos(theta) in [cos_bottom, cos_top].
  void AccumulateBox(int pixel, double phi0, double half, double cos_top, double cos_bottom, double* out) const;
  // The same from slot `slot` of the lit band (fast_search).
  void AccumulateBand(int slot, double phi0, double half, double cos_top, double cos_bottom, double* out) const;
  // The prediction of pixel i (sum over its first `points` footprint
  // points, 0 = all) into out[C]; false when none of them hit a surface.
  bool PredictPixel(int i, double x, double y, int points, double* out) const;
  // ScoreOf(Predict(x, y, stride, points)) for many positions at once (fast_search).
  std::vector<Score> ScorePositions(const std::vector<Eigen::Vector2d>& positions, const Eigen::MatrixXf& dy,
                                    const Eigen::VectorXd& w, int stride, int points, double min_amplitude,
                                    double max_amplitude, const Eigen::MatrixXf* r) const;
  // The coarse grid's distant boxes, scored through the Gram matrix of the
  // texels they cover (fast_search): the scores ScoreOf(PredictDistant(...))
  // gives, up to rounding.
  struct Box {
    double azimuth_deg, half_width_deg, top_deg;
  };
  std::vector<Score> ScoreBoxes(const std::vector<Box>& boxes, const Eigen::MatrixXf& dy, const Eigen::VectorXd& w,
                                int stride, double max_amplitude, const Eigen::MatrixXf* r) const;

  const Model& model_;
  NearFieldOptions options_;
  EnvGrid grid_;
  int kept_pixels_ = 0, points_per_pixel_ = 0, pixels_without_points_ = 0;
  std::vector<Eigen::Vector3f> points_;  // [kept_pixels * points_per_pixel], NaN x when the sample missed
  std::vector<int> kept_of_texel_;       // env texel -> kept column, -1 if pruned
  std::vector<double> cos_edge_;         // cos of the rows' polar edges, [env height + 1]
  std::vector<const float*> channel_a_;  // A's data per frame channel (the one channel of a grey model for all)
  std::vector<int> a_of_channel_;        // frame channel -> transport channel
  Eigen::MatrixXd environment_;          // [kept_texels x C], >= 0
  // The search's pixel subsets: every coarse_stride_-th and every
  // refine_stride_-th kept pixel (Fit's schedule).
  int coarse_stride_ = 1, refine_stride_ = 1;
  // fast_search: the lit transport A(i, n) x(n, c) of those pixels (the
  // slots), on the env grid's rows band_r0_ .. band_r0_ + band_rows_ - 1
  // (every row that has a kept texel), 0 at pruned texels, formed by
  // SetEnvironment: [frame channel][band_rows_ * W][slot]. Slot-minor, so
  // that the neighbouring pixels a sweep visits share cache lines.
  int band_r0_ = 0, band_rows_ = 0, band_slots_ = 0;
  std::vector<int> slot_of_pixel_;      // kept pixel -> slot, -1 = not copied
  std::vector<int> pixel_of_slot_;
  std::vector<float> band_;
};

}  // namespace umbra
