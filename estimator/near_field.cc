#include "estimator/near_field.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "estimator/conventions.h"
#include "estimator/embree_scene.h"
#include "estimator/nelder_mead.h"
#include "estimator/random.h"
#include "estimator/transport_geometry.h"

namespace umbra {

namespace {

constexpr double kDeg = kPi / 180;

double WrapDegrees(double a) {
  a = std::fmod(a, 360.0);
  return a < 0 ? a + 360 : a;
}

// Every kept texel of rows [r0, r1] that the box of azimuths [a0, a1]
// (radians, a1 - a0 <= 2 pi) and cos(theta) in [cos_bottom, cos_top]
// overlaps, with the fraction f of its solid angle inside the box:
// fn(kept column, f). Exact in solid angle (a box in (phi, cos theta)).
template <typename Fn>
void ForEachBoxTexel(const std::vector<double>& cos_edge, const std::vector<int>& kept_of_texel, int W, int r0,
                     int r1, double cos_top, double cos_bottom, double a0, double a1, Fn&& fn) {
  const double dph = 2 * kPi / W;
  const int j0 = static_cast<int>(std::floor(a0 / dph)), j1 = static_cast<int>(std::floor(a1 / dph));
  for (int r = r0; r <= r1; ++r) {
    const double c_hi = cos_edge[static_cast<size_t>(r)], c_lo = cos_edge[static_cast<size_t>(r) + 1];
    const double dcos = std::min(cos_top, c_hi) - std::max(cos_bottom, c_lo);
    if (dcos <= 0) continue;
    const double row_fraction = dcos / (dph * (c_hi - c_lo));
    for (int j = j0; j <= j1; ++j) {
      const double b = std::min(a1, (j + 1) * dph) - std::max(a0, j * dph);
      if (b <= 0) continue;
      const int kept = kept_of_texel[static_cast<size_t>(r * W + ((j % W) + W) % W)];
      if (kept >= 0) fn(kept, b * row_fraction);
    }
  }
}

// The env rows a polar band cos(theta) in [cos_bottom, cos_top] overlaps:
// r = floor(acos(c) / dtheta) for the two bounds, found among the rows'
// edge cosines (descending) instead of by acos; a bound within rounding of
// an edge may take the neighbouring row, whose overlap is then ~0.
int RowOf(const std::vector<double>& cos_edge, double c) {
  const auto it = std::upper_bound(cos_edge.begin(), cos_edge.end(), c, std::greater<>());
  return static_cast<int>(it - cos_edge.begin()) - 1;
}

// The fit of dy by a p, from the weighted sums num = <p, W dy>,
// den = <p, W p> and, with a gain direction r, pr = <p, W r>, rr = <r, W r>,
// rd = <r, W dy>.
struct Sums {
  double num = 0, den = 0, pr = 0, rr = 0, rd = 0;
};

// The amplitude a minimising sum w (dy - a p)^2 within its bounds, with the
// gain direction profiled out (p and dy minus their projections on r), and
// the chi2 it removes, 2 a num - a^2 den (num^2 / den when a is inside
// them): z = sqrt of that, negative when even the best amplitude adds chi2.
template <typename Score>
Score FinishScore(Sums s, bool has_r, double min_amplitude, double max_amplitude) {
  double gain = 0;
  if (has_r && s.rr > 0) {
    gain = s.pr / s.rr;
    s.num -= s.pr * s.rd / s.rr;
    s.den -= s.pr * s.pr / s.rr;
  }
  Score out;
  if (s.den > 0 && std::isfinite(s.num) && s.num > 0) {
    out.amplitude = std::clamp(s.num / s.den, min_amplitude, max_amplitude);
    const double removed = 2 * out.amplitude * s.num - out.amplitude * out.amplitude * s.den;
    out.z = removed > 0 ? std::sqrt(removed) : -std::sqrt(-removed);
    out.gain = gain;
  }
  return out;
}

}  // namespace

std::vector<std::string> NearFieldOptions::Check() const {
  std::vector<std::string> bad;
  auto finite_positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!finite_positive(height_m) || height_m > 10) bad.push_back("height_m must be in (0, 10]");
  if (!finite_positive(radius_m) || radius_m > 5 || !(2 * radius_m <= height_m))
    bad.push_back("radius_m must be in (0, 5] and at most height_m / 2");
  if (!std::isfinite(ground_z) || std::abs(ground_z) > 1e5) bad.push_back("ground_z must be finite, |ground_z| <= 1e5");
  if (!finite_positive(min_distance_m) || !(max_distance_m > min_distance_m) || max_distance_m > 1000)
    bad.push_back("min_distance_m must be > 0 and below max_distance_m <= 1000");
  if (!std::isfinite(search_half_width_deg) || search_half_width_deg < 0 || search_half_width_deg > 180)
    bad.push_back("search_half_width_deg must be in [0, 180]");
  if (!finite_positive(azimuth_step_deg) || azimuth_step_deg > 90) bad.push_back("azimuth_step_deg must be in (0, 90]");
  if (distance_steps < 1 || distance_steps > 200) bad.push_back("distance_steps must be in [1, 200]");
  if (!(min_amplitude > 0) || !(max_amplitude >= min_amplitude) || max_amplitude > 100)
    bad.push_back("min_amplitude must be > 0 and at most max_amplitude <= 100");
  return bad;
}

NearFieldModel::NearFieldModel(const Model& model, const Scene& scene, NearFieldOptions options)
    : model_(model), options_(options), grid_(model.transport.grid) {
  const std::vector<std::string> bad = options_.Check();
  if (!bad.empty()) throw std::invalid_argument("near_field options: " + bad.front());
  const Transport& t = model.transport;
  if (scene.model.width != t.image_width || scene.model.height != t.image_height ||
      scene.model.env_height != grid_.height || scene.model.env_width != grid_.width)
    throw std::invalid_argument("near_field: the scene's model image or env size differs from the model's (" +
                                scene.source + ")");
  kept_pixels_ = model.kept_pixels();
  points_per_pixel_ = std::max(1, scene.model.samples_per_pixel);
  kept_of_texel_.assign(static_cast<size_t>(grid_.size()), -1);
  for (int r = 0; r <= grid_.height; ++r) cos_edge_.push_back(std::cos(r * kPi / grid_.height));
  for (int c = 0; c < 3; ++c) {
    a_of_channel_.push_back(t.channels > 1 ? std::min(c, static_cast<int>(t.A.size()) - 1) : 0);
    channel_a_.push_back(t.A[static_cast<size_t>(a_of_channel_.back())].data());
  }
  for (size_t n = 0; n < t.kept_texels.size(); ++n) kept_of_texel_[static_cast<size_t>(t.kept_texels[n])] = static_cast<int>(n);
  coarse_stride_ = std::clamp(kept_pixels_ / 2048, 1, 8);
  refine_stride_ = std::clamp(kept_pixels_ / 4096, 1, 4);

  if (options_.fast_search && !t.kept_texels.empty()) {
    // The band's slots and rows (its values come with the environment): the
    // search reads a few texel boxes per pixel, which in the column-major A
    // are a cache miss each.
    const int W = grid_.width;
    const auto [lo, hi] = std::minmax_element(t.kept_texels.begin(), t.kept_texels.end());
    band_r0_ = *lo / W;
    band_rows_ = *hi / W - band_r0_ + 1;
    slot_of_pixel_.assign(static_cast<size_t>(kept_pixels_), -1);
    for (int i = 0; i < kept_pixels_; ++i)
      if (i % coarse_stride_ == 0 || i % refine_stride_ == 0) {
        slot_of_pixel_[static_cast<size_t>(i)] = static_cast<int>(pixel_of_slot_.size());
        pixel_of_slot_.push_back(i);
      }
    band_slots_ = static_cast<int>(pixel_of_slot_.size());
  }

  // The transport's own footprint points: each pixel's stream seeded by
  // (seed, pixel) and its footprint drawn first, as BuildTransport does.
  const EmbreeScene embree(scene.surfaces);
  const CameraModel camera = scene.camera.Rescaled(scene.model.width, scene.model.height);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  points_.assign(static_cast<size_t>(kept_pixels_) * points_per_pixel_, Eigen::Vector3f(nan, nan, nan));
  std::vector<int> missing(static_cast<size_t>(kept_pixels_), 0);
  tbb::parallel_for(0, kept_pixels_, [&](int i) {
    const int pixel = t.kept_pixels[static_cast<size_t>(i)];
    Random rng(scene.model.seed, static_cast<std::uint64_t>(pixel));
    std::vector<std::array<double, 2>> strata;
    std::vector<transport_detail::SurfacePoint> points;
    std::uint64_t rays = 0;
    transport_detail::TraceFootprint(embree, camera, grid_, scene, t.channels, pixel, rng, &strata, &points, &rays);
    const int n = std::min<int>(points_per_pixel_, static_cast<int>(points.size()));
    for (int k = 0; k < n; ++k)
      points_[static_cast<size_t>(i) * points_per_pixel_ + k] = points[static_cast<size_t>(k)].origin.cast<float>();
    missing[static_cast<size_t>(i)] = n == 0;
  });
  for (int m : missing) pixels_without_points_ += m;
}

void NearFieldModel::SetEnvironment(const Eigen::MatrixXd& environment) {
  if (environment.rows() != model_.kept_texels() || environment.cols() < 1 || environment.cols() > 3 ||
      (model_.transport.channels > 1 && environment.cols() != model_.transport.channels))
    throw std::invalid_argument("near_field: environment must be [kept_texels x channels], 1 to 3 channels");
  environment_ = environment.unaryExpr([](double v) { return std::isfinite(v) && v > 0 ? v : 0.0; });
  if (band_slots_ > 0) {
    // The lit band: A(i, n) x(n, c) for the slots' pixels, per frame channel.
    const Transport& t = model_.transport;
    const int W = grid_.width;
    const size_t C = static_cast<size_t>(environment_.cols());
    const size_t band_size = static_cast<size_t>(band_rows_) * W, slots = static_cast<size_t>(band_slots_);
    band_.assign(C * band_size * slots, 0.0f);
    tbb::parallel_for(0, static_cast<int>(t.kept_texels.size()), [&](int n) {
      const int texel = t.kept_texels[static_cast<size_t>(n)];
      const size_t at = static_cast<size_t>(texel / W - band_r0_) * W + static_cast<size_t>(texel % W);
      for (size_t c = 0; c < C; ++c) {
        const float* column = channel_a_[c] + static_cast<size_t>(n) * static_cast<size_t>(kept_pixels_);
        const double x = environment_(n, static_cast<Eigen::Index>(c));
        float* out = band_.data() + (c * band_size + at) * slots;
        for (size_t slot = 0; slot < slots; ++slot)
          out[slot] = static_cast<float>(column[pixel_of_slot_[slot]] * x);
      }
    });
  }
}

void NearFieldModel::AccumulateBox(int pixel, double phi0, double half, double cos_top, double cos_bottom,
                                   double* out) const {
  const int H = grid_.height, W = grid_.width;
  const int r0 = std::max(0, RowOf(cos_edge_, cos_top));
  const int r1 = std::min(H - 1, RowOf(cos_edge_, cos_bottom));
  const int C = static_cast<int>(environment_.cols());
  const size_t rows = static_cast<size_t>(model_.kept_pixels());
  ForEachBoxTexel(cos_edge_, kept_of_texel_, W, r0, r1, cos_top, cos_bottom, phi0 - half, phi0 + half,
                  [&](int kept, double f) {
                    for (int c = 0; c < C; ++c)
                      out[c] += f * channel_a_[static_cast<size_t>(c)][static_cast<size_t>(kept) * rows + pixel] *
                                environment_(kept, c);
                  });
}

void NearFieldModel::AccumulateBand(int slot, double phi0, double half, double cos_top, double cos_bottom,
                                    double* out) const {
  // The texels and fractions of AccumulateBox (a pruned texel adds an exact
  // 0), from the lit band (A x, float): the box's columns and their
  // azimuth overlaps once, then per row one weighted sum (the row's polar
  // fraction factored out, so the sums agree with AccumulateBox's to
  // rounding, not to the bit).
  const int H = grid_.height, W = grid_.width;
  const double dph = 2 * kPi / W;
  const int r0 = std::max(band_r0_, RowOf(cos_edge_, cos_top));
  const int r1 = std::min({H - 1, band_r0_ + band_rows_ - 1, RowOf(cos_edge_, cos_bottom)});
  if (r1 < r0) return;
  const double a0 = phi0 - half, a1 = phi0 + half;
  const int j0 = static_cast<int>(std::floor(a0 / dph)), j1 = static_cast<int>(std::floor(a1 / dph));
  constexpr int kMaxColumns = 64;
  if (j1 - j0 + 1 > kMaxColumns) {  // wider than any capsule the search tries: the general path
    AccumulateBox(pixel_of_slot_[static_cast<size_t>(slot)], phi0, half, cos_top, cos_bottom, out);
    return;
  }
  std::array<int, kMaxColumns> columns;
  std::array<double, kMaxColumns> overlaps;
  size_t n_columns = 0;
  int col = ((j0 % W) + W) % W;
  for (int j = j0; j <= j1; ++j, col = col + 1 == W ? 0 : col + 1) {
    const double b = std::min(a1, (j + 1) * dph) - std::max(a0, j * dph);
    if (b <= 0) continue;
    columns[n_columns] = col;
    overlaps[n_columns++] = b;
  }
  const int C = static_cast<int>(environment_.cols());
  const size_t band_size = static_cast<size_t>(band_rows_) * W;
  const size_t slots = static_cast<size_t>(band_slots_);
  const float* lit = band_.data() + static_cast<size_t>(slot);
  for (int r = r0; r <= r1; ++r) {
    const double c_hi = cos_edge_[static_cast<size_t>(r)], c_lo = cos_edge_[static_cast<size_t>(r) + 1];
    const double dcos = std::min(cos_top, c_hi) - std::max(cos_bottom, c_lo);
    if (dcos <= 0) continue;
    const double row_fraction = dcos / (dph * (c_hi - c_lo));
    const size_t row = static_cast<size_t>(r - band_r0_) * W;
    for (int c = 0; c < C; ++c) {
      const float* a = lit + (static_cast<size_t>(c) * band_size + row) * slots;
      double sum = 0;
      for (size_t k = 0; k < n_columns; ++k) sum += overlaps[k] * a[static_cast<size_t>(columns[k]) * slots];
      out[c] += row_fraction * sum;
    }
  }
}

bool NearFieldModel::PredictPixel(int i, double x, double y, int points, double* out) const {
  const int C = static_cast<int>(std::max<Eigen::Index>(1, environment_.cols()));
  const int slot = slot_of_pixel_.empty() ? -1 : slot_of_pixel_[static_cast<size_t>(i)];
  const double R = options_.radius_m, H = options_.height_m;
  std::array<double, 3> acc{};
  int used = 0;
  const int K = points > 0 ? std::min(points, points_per_pixel_) : points_per_pixel_;
  for (int k = 0; k < K; ++k) {
    const Eigen::Vector3f& q = points_[static_cast<size_t>(i) * points_per_pixel_ + k];
    if (!std::isfinite(q.x())) continue;
    ++used;
    const double dx = x - q.x(), dy = y - q.y();
    const double d = std::sqrt(dx * dx + dy * dy);
    if (!(d > 1.02 * R)) continue;  // the point is inside the capsule's footprint: no such position
    const double h0 = q.z() - options_.ground_z;
    // Foot: the capsule's base at the ground, seen from a point h0 above it.
    const double cos_bottom = -h0 / std::sqrt(d * d + h0 * h0);  // cos(theta) = sin(elevation)
    // Top: the highest point of the top cap (a sphere of radius R at height H - R).
    const double hc = H - R - h0, L = std::sqrt(d * d + hc * hc);
    const double sa = hc / L, ca = d / L, sb = std::min(1.0, R / L), cb = std::sqrt(std::max(0.0, 1 - sb * sb));
    const double cos_top = std::min(1.0, sa * cb + ca * sb);
    const double phi0 = std::atan2(dy, dx);
    const double half = std::asin(std::min(1.0, R / d));
    if (slot >= 0)
      AccumulateBand(slot, phi0 < 0 ? phi0 + 2 * kPi : phi0, half, cos_top, cos_bottom, acc.data());
    else
      AccumulateBox(i, phi0 < 0 ? phi0 + 2 * kPi : phi0, half, cos_top, cos_bottom, acc.data());
  }
  if (used == 0) return false;
  for (int c = 0; c < C; ++c) out[c] = -acc[static_cast<size_t>(c)] / used;
  return true;
}

Eigen::MatrixXf NearFieldModel::Predict(double x, double y, int stride, int points) const {
  const int C = static_cast<int>(std::max<Eigen::Index>(1, environment_.cols()));
  Eigen::MatrixXf p = Eigen::MatrixXf::Zero(kept_pixels_, C);
  if (!has_environment()) return p;
  stride = std::max(1, stride);
  // Pixels are independent: in parallel over blocks of strided pixels (the
  // fit's cost is hundreds of these; each pixel's sum is the same whatever
  // the split, so the result does not depend on the thread count).
  const int n = (kept_pixels_ + stride - 1) / stride;
  tbb::parallel_for(tbb::blocked_range<int>(0, n, 256), [&](const tbb::blocked_range<int>& block) {
    std::array<double, 3> value{};
    for (int j = block.begin(); j < block.end(); ++j) {
      const int i = j * stride;
      if (!PredictPixel(i, x, y, points, value.data())) continue;
      for (int c = 0; c < C; ++c) p(i, c) = static_cast<float>(value[static_cast<size_t>(c)]);
    }
  });
  return p;
}

std::vector<NearFieldModel::Score> NearFieldModel::ScorePositions(const std::vector<Eigen::Vector2d>& positions,
                                                                  const Eigen::MatrixXf& dy, const Eigen::VectorXd& w,
                                                                  int stride, int points, double min_amplitude,
                                                                  double max_amplitude, const Eigen::MatrixXf* r) const {
  // Pixel-outer: each pixel's footprint points and band are read once for
  // all positions, and the score's sums are accumulated without forming the
  // predictions. Fixed blocks summed in order, so the result does not
  // depend on the thread count; the sums are those of ScoreOf(Predict(...))
  // in another order (equal to rounding).
  const size_t G = positions.size();
  const int C = static_cast<int>(std::min<Eigen::Index>(std::max<Eigen::Index>(1, environment_.cols()), dy.cols()));
  stride = std::max(1, stride);
  const int n = (kept_pixels_ + stride - 1) / stride;
  constexpr int kBlock = 128;
  const int n_blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::vector<Sums>> partial(static_cast<size_t>(n_blocks), std::vector<Sums>(G));
  std::vector<Sums> common(static_cast<size_t>(n_blocks));
  tbb::parallel_for(0, n_blocks, [&](int block) {
    std::vector<Sums>& sums = partial[static_cast<size_t>(block)];
    std::array<double, 3> value{};
    for (int j = block * kBlock; j < std::min(n, (block + 1) * kBlock); ++j) {
      const int i = j * stride;
      const double wi = w[i];
      if (!(wi > 0)) continue;
      bool any = false;
      for (int c = 0; c < C; ++c) {
        const double di = dy(i, c);
        if (!std::isfinite(di)) continue;
        any = true;
        if (r) {
          const double ri = (*r)(i, c);
          common[static_cast<size_t>(block)].rr += ri * wi * ri;
          common[static_cast<size_t>(block)].rd += ri * wi * di;
        }
      }
      if (!any) continue;
      for (size_t g = 0; g < G; ++g) {
        if (!PredictPixel(i, positions[g].x(), positions[g].y(), points, value.data())) continue;
        Sums& s = sums[g];
        for (int c = 0; c < C; ++c) {
          const double di = dy(i, c);
          if (!std::isfinite(di)) continue;
          const double pi = static_cast<float>(value[static_cast<size_t>(c)]);  // as Predict stores it
          s.num += pi * wi * di;
          s.den += pi * wi * pi;
          if (r) s.pr += pi * wi * (*r)(i, c);
        }
      }
    }
  });
  Sums total_common;
  for (const Sums& c : common) {
    total_common.rr += c.rr;
    total_common.rd += c.rd;
  }
  std::vector<Score> scores(G);
  for (size_t g = 0; g < G; ++g) {
    Sums s = total_common;
    for (const auto& block : partial) {
      s.num += block[g].num;
      s.den += block[g].den;
      s.pr += block[g].pr;
    }
    scores[g] = FinishScore<Score>(s, r != nullptr, min_amplitude, max_amplitude);
  }
  return scores;
}

Eigen::MatrixXf NearFieldModel::PredictDistant(double azimuth_deg, double half_width_deg, double top_deg,
                                               int stride) const {
  const int C = static_cast<int>(std::max<Eigen::Index>(1, environment_.cols()));
  Eigen::MatrixXf p = Eigen::MatrixXf::Zero(kept_pixels_, C);
  if (!has_environment()) return p;
  stride = std::max(1, stride);
  const int H = grid_.height, W = grid_.width;
  const double cos_top = std::sin(std::clamp(top_deg, 0.0, 90.0) * kDeg), cos_bottom = 0;
  const double phi0 = WrapDegrees(azimuth_deg) * kDeg, half = std::clamp(half_width_deg, 0.0, 180.0) * kDeg;
  // In parallel over pixel blocks, each walking the box's texels in the same
  // order: every pixel's sum is the same whatever the split.
  const int n = (kept_pixels_ + stride - 1) / stride;
  tbb::parallel_for(tbb::blocked_range<int>(0, n, 2048), [&](const tbb::blocked_range<int>& block) {
    const int first = block.begin() * stride, last = std::min(kept_pixels_, block.end() * stride);
    ForEachBoxTexel(cos_edge_, kept_of_texel_, W, 0, H / 2 - 1, cos_top, cos_bottom, phi0 - half, phi0 + half,
                    [&](int kept, double f) {
                      for (int c = 0; c < C; ++c) {
                        const float g = static_cast<float>(f * environment_(kept, c));
                        const float* a = channel_a_[static_cast<size_t>(c)] + static_cast<size_t>(kept) * kept_pixels_;
                        for (int i = first; i < last; i += stride) p(i, c) -= g * a[i];
                      }
                    });
  });
  return p;
}

NearFieldModel::Score NearFieldModel::ScoreOf(const Eigen::MatrixXf& p, const Eigen::MatrixXf& dy,
                                              const Eigen::VectorXd& w, int stride, double min_amplitude,
                                              double max_amplitude, const Eigen::MatrixXf* r) const {
  Sums sums;
  double &num = sums.num, &den = sums.den, &pr = sums.pr, &rr = sums.rr, &rd = sums.rd;
  const int C = static_cast<int>(std::min(p.cols(), dy.cols()));
  for (int i = 0; i < kept_pixels_; i += stride) {
    const double wi = w[i];
    if (!(wi > 0)) continue;
    for (int c = 0; c < C; ++c) {
      const double pi = p(i, c), di = dy(i, c);
      if (!std::isfinite(di)) continue;
      num += pi * wi * di;
      den += pi * wi * pi;
      if (r) {
        const double ri = (*r)(i, c);
        pr += pi * wi * ri;
        rr += ri * wi * ri;
        rd += ri * wi * di;
      }
    }
  }
  return FinishScore<Score>(sums, r != nullptr, min_amplitude, max_amplitude);
}

std::vector<NearFieldModel::Score> NearFieldModel::ScoreBoxes(const std::vector<Box>& boxes, const Eigen::MatrixXf& dy,
                                                              const Eigen::VectorXd& w, int stride,
                                                              double max_amplitude, const Eigen::MatrixXf* r) const {
  // A box's change is p = -A_S g with g_n = f_n x_n on the texels S it
  // covers, so <p, W dy> = -g . (A_S^T W dy), <p, W p> = g^T (A_S^T W A_S) g
  // and <p, W r> = -g . (A_S^T W r): one Gram matrix over the union of the
  // boxes' texels replaces a pass over A's columns per box.
  const int H = grid_.height, W = grid_.width;
  const int C = static_cast<int>(std::min<Eigen::Index>(std::max<Eigen::Index>(1, environment_.cols()), dy.cols()));
  std::vector<int> local_of_kept(static_cast<size_t>(model_.kept_texels()), -1), universe;
  std::vector<std::vector<std::pair<int, double>>> members(boxes.size());
  for (size_t b = 0; b < boxes.size(); ++b) {
    const double cos_top = std::sin(std::clamp(boxes[b].top_deg, 0.0, 90.0) * kDeg);
    const double phi0 = WrapDegrees(boxes[b].azimuth_deg) * kDeg;
    const double half = std::clamp(boxes[b].half_width_deg, 0.0, 180.0) * kDeg;
    ForEachBoxTexel(cos_edge_, kept_of_texel_, W, 0, H / 2 - 1, cos_top, 0, phi0 - half, phi0 + half,
                    [&](int kept, double f) {
                      int& local = local_of_kept[static_cast<size_t>(kept)];
                      if (local < 0) {
                        local = static_cast<int>(universe.size());
                        universe.push_back(kept);
                      }
                      members[b].emplace_back(local, f);
                    });
  }
  std::vector<int> pixels;  // the strided pixels with a weight, as ScoreOf takes them
  for (int i = 0; i < kept_pixels_; i += stride)
    if (w[i] > 0) pixels.push_back(i);
  const Eigen::Index P = static_cast<Eigen::Index>(pixels.size()), S = static_cast<Eigen::Index>(universe.size());
  // Per frame channel: u = A_S^T W dy, v = A_S^T W r, M = A_S^T W A_S
  // (W without the pixels whose dy is not finite in that channel), rr, rd.
  std::vector<Eigen::VectorXd> u(static_cast<size_t>(C)), v(static_cast<size_t>(C));
  std::vector<Eigen::MatrixXd> M(static_cast<size_t>(C));
  std::vector<Eigen::VectorXf> mask(static_cast<size_t>(C));
  Sums common;
  for (int c = 0; c < C; ++c) {
    const float* a = channel_a_[static_cast<size_t>(c)];
    Eigen::MatrixXf As(P, S);
    for (Eigen::Index s = 0; s < S; ++s) {
      const float* column = a + static_cast<size_t>(universe[static_cast<size_t>(s)]) * static_cast<size_t>(kept_pixels_);
      for (Eigen::Index q = 0; q < P; ++q) As(q, s) = column[pixels[static_cast<size_t>(q)]];
    }
    Eigen::VectorXf& m = mask[static_cast<size_t>(c)];
    m.resize(P);
    Eigen::VectorXd wdy(P), wr = Eigen::VectorXd::Zero(P);
    for (Eigen::Index q = 0; q < P; ++q) {
      const int i = pixels[static_cast<size_t>(q)];
      const double di = dy(i, c);
      const bool use = std::isfinite(di);
      m[q] = use ? static_cast<float>(w[i]) : 0.0f;
      wdy[q] = use ? w[i] * di : 0;
      if (r && use) {
        const double ri = (*r)(i, c);
        wr[q] = w[i] * ri;
        common.rr += ri * w[i] * ri;
        common.rd += ri * w[i] * di;
      }
    }
    const Eigen::MatrixXd As_d = As.cast<double>();
    u[static_cast<size_t>(c)] = As_d.transpose() * wdy;
    if (r) v[static_cast<size_t>(c)] = As_d.transpose() * wr;
    int same = -1;  // an earlier channel with the same rows of A and the same weights
    for (int e = 0; e < c && same < 0; ++e)
      if (a_of_channel_[static_cast<size_t>(e)] == a_of_channel_[static_cast<size_t>(c)] && mask[static_cast<size_t>(e)] == m)
        same = e;
    if (same >= 0) {
      M[static_cast<size_t>(c)] = M[static_cast<size_t>(same)];
    } else {
      const Eigen::MatrixXf weighted = m.cwiseSqrt().asDiagonal() * As;
      Eigen::MatrixXf gram = Eigen::MatrixXf::Zero(S, S);
      gram.selfadjointView<Eigen::Lower>().rankUpdate(weighted.transpose());
      M[static_cast<size_t>(c)] = gram.selfadjointView<Eigen::Lower>().toDenseMatrix().cast<double>();
    }
  }
  std::vector<Score> scores(boxes.size());
  tbb::parallel_for(0, static_cast<int>(boxes.size()), [&](int b) {
    const auto& box = members[static_cast<size_t>(b)];
    Sums sums = common;
    std::vector<double> g(box.size());
    for (int c = 0; c < C; ++c) {
      for (size_t k = 0; k < box.size(); ++k)
        g[k] = box[k].second * environment_(universe[static_cast<size_t>(box[k].first)], c);
      const Eigen::MatrixXd& Mc = M[static_cast<size_t>(c)];
      for (size_t k = 0; k < box.size(); ++k) {
        const int n = box[k].first;
        sums.num -= g[k] * u[static_cast<size_t>(c)][n];
        if (r) sums.pr -= g[k] * v[static_cast<size_t>(c)][n];
        double row = 0;
        for (size_t l = 0; l < box.size(); ++l) row += Mc(n, box[l].first) * g[l];
        sums.den += g[k] * row;
      }
    }
    scores[static_cast<size_t>(b)] = FinishScore<Score>(sums, r != nullptr, 0, max_amplitude);
  });
  return scores;
}

NearFieldFit NearFieldModel::Fit(const Eigen::MatrixXf& dy, const Eigen::VectorXd& w, double seed_azimuth_deg,
                                 const Eigen::MatrixXf* gain_direction) const {
  NearFieldFit fit;
  if (!has_environment() || dy.rows() != kept_pixels_ || w.size() != kept_pixels_ || !std::isfinite(seed_azimuth_deg))
    return fit;
  const Eigen::MatrixXf* r =
      gain_direction && gain_direction->rows() == dy.rows() && gain_direction->cols() == dy.cols() && gain_direction->allFinite()
          ? gain_direction
          : nullptr;
  // The schedule (docs/NEAR_FIELD.md has its cost): coarse grids on every
  // kCoarseStride-th pixel (at least 2048 of them) with one footprint point,
  // the simplex on every kRefineStride-th (at least 4096) with two, the
  // final change at every pixel with all.
  const int kCoarseStride = coarse_stride_;
  const int kRefineStride = refine_stride_;
  const double lo = options_.min_amplitude, hi = options_.max_amplitude;
  const double seed = WrapDegrees(seed_azimuth_deg);
  const double span = options_.search_half_width_deg, step = options_.azimuth_step_deg;
  const int n_az = 1 + 2 * static_cast<int>(std::floor(span / step));
  const int n_d = options_.distance_steps;
  const double log_min = std::log(options_.min_distance_m), log_max = std::log(options_.max_distance_m);
  auto distance_at = [&](int k) { return n_d == 1 ? options_.min_distance_m : std::exp(log_min + (log_max - log_min) * k / (n_d - 1)); };
  auto azimuth_at = [&](int a) { return seed + (a - (n_az - 1) / 2) * step; };

  // Coarse near grid (every kCoarseStride-th pixel): in parallel over pixel
  // blocks for all positions at once (fast_search), else over positions.
  std::vector<Score> coarse(static_cast<size_t>(n_az) * n_d);
  std::vector<Eigen::Vector2d> grid_positions(coarse.size());
  for (int g = 0; g < n_az * n_d; ++g) {
    const double az = azimuth_at(g / n_d) * kDeg, d = distance_at(g % n_d);
    grid_positions[static_cast<size_t>(g)] = {d * std::cos(az), d * std::sin(az)};
  }
  if (options_.fast_search) {
    coarse = ScorePositions(grid_positions, dy, w, kCoarseStride, 1, lo, hi, r);
  } else {
    tbb::parallel_for(0, n_az * n_d, [&](int g) {
      const Eigen::Vector2d& q = grid_positions[static_cast<size_t>(g)];
      coarse[static_cast<size_t>(g)] = ScoreOf(Predict(q.x(), q.y(), kCoarseStride, 1), dy, w, kCoarseStride, lo, hi, r);
    });
  }
  int best = -1;
  for (int g = 0; g < n_az * n_d; ++g)
    if (coarse[static_cast<size_t>(g)].z > 0 && (best < 0 || coarse[static_cast<size_t>(g)].z > coarse[static_cast<size_t>(best)].z))
      best = g;
  fit.evaluations = n_az * n_d;
  // Coarse distant boxes.
  const std::array<double, 6> halves{2, 3.5, 5, 7.5, 11, 16};
  const std::array<double, 5> tops{10, 20, 30, 45, 60};
  const int n_box = n_az * static_cast<int>(halves.size() * tops.size());
  std::vector<Box> box_list(static_cast<size_t>(n_box));
  for (int g = 0; g < n_box; ++g) {
    const int a = g / static_cast<int>(halves.size() * tops.size()), rest = g % static_cast<int>(halves.size() * tops.size());
    box_list[static_cast<size_t>(g)] = {azimuth_at(a), halves[static_cast<size_t>(rest / tops.size())],
                                        tops[static_cast<size_t>(rest % tops.size())]};
  }
  std::vector<Score> boxes(static_cast<size_t>(n_box));
  if (options_.fast_search) {
    boxes = ScoreBoxes(box_list, dy, w, kCoarseStride, hi, r);
  } else {
    tbb::parallel_for(0, n_box, [&](int g) {
      const Box& b = box_list[static_cast<size_t>(g)];
      boxes[static_cast<size_t>(g)] =
          ScoreOf(PredictDistant(b.azimuth_deg, b.half_width_deg, b.top_deg, kCoarseStride), dy, w, kCoarseStride, 0, hi, r);
    });
  }
  fit.evaluations += n_box;
  int best_box = -1;
  for (int g = 0; g < n_box; ++g)
    if (boxes[static_cast<size_t>(g)].z > 0 && (best_box < 0 || boxes[static_cast<size_t>(g)].z > boxes[static_cast<size_t>(best_box)].z))
      best_box = g;

  // Refinements at every pixel: near in (log d, azimuth), distant in (azimuth, half width, top).
  if (best_box >= 0) {
    const int a = best_box / static_cast<int>(halves.size() * tops.size()), rest = best_box % static_cast<int>(halves.size() * tops.size());
    Eigen::VectorXd x0(3);
    x0 << azimuth_at(a), halves[static_cast<size_t>(rest / tops.size())], tops[static_cast<size_t>(rest % tops.size())];
    int evals = 0;
    const NelderMeadMinimum m = MinimizeNelderMead(
        [&](const Eigen::VectorXd& v) {
          ++evals;
          const Score s = ScoreOf(
              PredictDistant(v[0], std::clamp(v[1], 0.5, 60.0), std::clamp(v[2], 2.0, 89.0), kRefineStride), dy, w,
              kRefineStride, 0, hi, r);
          return -s.z;
        },
        x0, 2.0, 0.2, 40);
    fit.evaluations += evals;
    // Its score at every pixel, comparable with the near one's below.
    fit.z_distant = std::max(
        0.0, ScoreOf(PredictDistant(m.x[0], std::clamp(m.x[1], 0.5, 60.0), std::clamp(m.x[2], 2.0, 89.0)), dy, w, 1, 0, hi, r).z);
    ++fit.evaluations;
    fit.distant_azimuth_deg = WrapDegrees(m.x[0]);
    fit.distant_width_deg = 2 * std::clamp(m.x[1], 0.5, 60.0);
    fit.distant_top_deg = std::clamp(m.x[2], 2.0, 89.0);
  }
  if (best < 0) return fit;
  const double log_lo = std::log(0.8 * options_.min_distance_m), log_hi = std::log(1.25 * options_.max_distance_m);
  auto position = [&](const Eigen::VectorXd& v, double* x, double* y) {
    const double d = std::exp(std::clamp(v[0], log_lo, log_hi)), az = v[1] * kDeg;
    *x = d * std::cos(az);
    *y = d * std::sin(az);
  };
  // The simplex from the best coarse position and from the best one at
  // least three azimuth steps from it (the score is often flat along the
  // size-distance ridge and can have a second ridge), in parallel.
  int second = -1;
  for (int g = 0; g < n_az * n_d; ++g)
    if (coarse[static_cast<size_t>(g)].z > 0 && std::abs(g / n_d - best / n_d) >= 3 &&
        (second < 0 || coarse[static_cast<size_t>(g)].z > coarse[static_cast<size_t>(second)].z))
      second = g;
  const std::vector<int> starts = second >= 0 ? std::vector<int>{best, second} : std::vector<int>{best};
  std::vector<NelderMeadMinimum> minima(starts.size());
  std::vector<int> evals(starts.size(), 0);
  tbb::parallel_for(0, static_cast<int>(starts.size()), [&](int s) {
    // Scaled so one step in log distance weighs like one in azimuth: 0.05 ~ 1.5 degrees.
    Eigen::VectorXd scaled0(2);
    scaled0 << std::log(distance_at(starts[static_cast<size_t>(s)] % n_d)) / 0.05 * 1.5,
        azimuth_at(starts[static_cast<size_t>(s)] / n_d);
    minima[static_cast<size_t>(s)] = MinimizeNelderMead(
        [&](const Eigen::VectorXd& u) {
          ++evals[static_cast<size_t>(s)];
          Eigen::VectorXd v(2);
          v << u[0] * 0.05 / 1.5, u[1];
          double x, y;
          position(v, &x, &y);
          if (options_.fast_search)
            return -ScorePositions({Eigen::Vector2d(x, y)}, dy, w, kRefineStride, 2, lo, hi, r)[0].z;
          return -ScoreOf(Predict(x, y, kRefineStride, 2), dy, w, kRefineStride, lo, hi, r).z;
        },
        scaled0, 1.5, 0.1, 40);
  });
  size_t pick = 0;
  for (size_t s = 0; s < minima.size(); ++s) {
    fit.evaluations += evals[s];
    if (minima[s].f < minima[pick].f) pick = s;
  }
  const NelderMeadMinimum& m = minima[pick];
  Score best_score;
  Eigen::VectorXd v(2);
  v << m.x[0] * 0.05 / 1.5, m.x[1];
  position(v, &fit.x_m, &fit.y_m);
  Eigen::MatrixXf p = Predict(fit.x_m, fit.y_m, 1);
  ++fit.evaluations;
  best_score = ScoreOf(p, dy, w, 1, lo, hi, r);
  if (!(best_score.z > 0)) return fit;
  fit.ok = true;
  fit.z_near = best_score.z;
  fit.amplitude = best_score.amplitude;
  fit.change = p * static_cast<float>(best_score.amplitude);
  if (r) fit.change -= *r * static_cast<float>(best_score.amplitude * best_score.gain);
  fit.distance_m = std::hypot(fit.x_m, fit.y_m);
  fit.azimuth_deg = WrapDegrees(std::atan2(fit.y_m, fit.x_m) / kDeg);
  fit.elevation_deg = std::atan2(options_.ground_z + options_.height_m / 2, fit.distance_m) / kDeg;
  fit.width_deg = 2 * std::asin(std::min(1.0, options_.radius_m / fit.distance_m)) / kDeg;
  fit.log_likelihood_ratio = 0.5 * (fit.z_near * fit.z_near - fit.z_distant * fit.z_distant);
  return fit;
}

}  // namespace umbra
