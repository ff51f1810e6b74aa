// The smoothness prior D^T D: the graph Laplacian of the kept texels with
// 4-neighbours, azimuth wrapping around, dropped texels coupling nothing.
#include <algorithm>
#include <numeric>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "estimator/equirect.h"
#include "estimator/regularizer.h"

namespace umbra {
namespace {

std::vector<int> AllTexels(const EnvGrid& g) {
  std::vector<int> v(g.size());
  std::iota(v.begin(), v.end(), 0);
  return v;
}

// Independent reference: the unordered neighbour pairs (texel indices) of the
// grid: east (wrapping in azimuth) and south, no coupling across the poles.
std::set<std::pair<int, int>> GridPairs(const EnvGrid& g) {
  std::set<std::pair<int, int>> pairs;
  for (int r = 0; r < g.height; ++r)
    for (int c = 0; c < g.width; ++c) {
      const int a = r * g.width + c;
      const int e = r * g.width + (c + 1) % g.width;
      pairs.insert({std::min(a, e), std::max(a, e)});
      if (r + 1 < g.height) pairs.insert({a, a + g.width});
    }
  return pairs;
}

// Kept pairs as positions in `kept`.
std::vector<std::pair<int, int>> KeptPairs(const EnvGrid& g, const std::vector<int>& kept) {
  std::vector<int> pos(g.size(), -1);
  for (size_t k = 0; k < kept.size(); ++k) pos[kept[k]] = static_cast<int>(k);
  std::vector<std::pair<int, int>> out;
  for (const auto& [a, b] : GridPairs(g))
    if (pos[a] >= 0 && pos[b] >= 0) out.push_back({pos[a], pos[b]});
  return out;
}

Eigen::MatrixXd ReferenceLaplacian(int n, const std::vector<std::pair<int, int>>& pairs) {
  Eigen::MatrixXd l = Eigen::MatrixXd::Zero(n, n);
  for (const auto& [a, b] : pairs) {
    l(a, a) += 1;
    l(b, b) += 1;
    l(a, b) -= 1;
    l(b, a) -= 1;
  }
  return l;
}

TEST(SmoothnessGram, FullGridIsTheWrappedGridLaplacian) {
  const EnvGrid g{4, 8};
  const std::vector<int> all = AllTexels(g);
  const Eigen::MatrixXd G = SmoothnessGram(g, all);
  ASSERT_EQ(G.rows(), g.size());
  ASSERT_EQ(G.cols(), g.size());
  // Edge count: H*W east pairs (wrapping) + (H-1)*W south pairs.
  EXPECT_EQ(SmoothnessEdgeCount(g, all), g.height * g.width + (g.height - 1) * g.width);
  EXPECT_EQ(SmoothnessEdgeCount(g, all), 56);
  // Symmetric, rows sum to zero, constant vector in the null space.
  EXPECT_EQ((G - G.transpose()).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_NEAR(G.rowwise().sum().cwiseAbs().maxCoeff(), 0.0, 1e-14);
  EXPECT_NEAR((G * Eigen::VectorXd::Ones(g.size())).norm(), 0.0, 1e-14);
  // Degrees: 3 in the polar rows (east, west, one vertical), 4 elsewhere.
  for (int r = 0; r < g.height; ++r)
    for (int c = 0; c < g.width; ++c)
      EXPECT_EQ(G(g.Index(r, c), g.Index(r, c)), (r == 0 || r == g.height - 1) ? 3.0 : 4.0) << r << "," << c;
  // Azimuth wraps: the last column couples to the first.
  for (int r = 0; r < g.height; ++r) {
    EXPECT_EQ(G(g.Index(r, 0), g.Index(r, g.width - 1)), -1.0);
    EXPECT_EQ(G(g.Index(r, g.width - 1), g.Index(r, 0)), -1.0);
  }
  // No coupling across the poles or between non-neighbours.
  EXPECT_EQ(G(g.Index(0, 0), g.Index(0, g.width / 2)), 0.0);
  EXPECT_EQ(G(g.Index(0, 0), g.Index(1, 1)), 0.0);
  EXPECT_EQ(G(g.Index(0, 0), g.Index(2, 0)), 0.0);
  // Exactly the reference Laplacian.
  const Eigen::MatrixXd ref = ReferenceLaplacian(g.size(), KeptPairs(g, all));
  EXPECT_EQ((G - ref).cwiseAbs().maxCoeff(), 0.0);
  // Positive semi-definite with a one-dimensional null space (the grid is connected).
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(G);
  ASSERT_EQ(eig.info(), Eigen::Success);
  EXPECT_NEAR(eig.eigenvalues()(0), 0.0, 1e-12);
  EXPECT_GT(eig.eigenvalues()(1), 1e-3);
  EXPECT_GE(eig.eigenvalues().minCoeff(), -1e-12);
  // The largest eigenvalue of a degree-<=4 Laplacian is at most 8.
  EXPECT_LE(eig.eigenvalues().maxCoeff(), 8.0 + 1e-12);
}

TEST(SmoothnessGram, QuadraticFormIsSumOfSquaredNeighbourDifferences) {
  const EnvGrid g{4, 8};
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01;
  for (bool drop : {false, true}) {
    std::vector<int> kept;
    for (int t = 0; t < g.size(); ++t)
      if (!drop || (t % 5 != 2 && t != 9)) kept.push_back(t);
    const Eigen::MatrixXd G = SmoothnessGram(g, kept);
    const auto pairs = KeptPairs(g, kept);
    EXPECT_EQ(SmoothnessEdgeCount(g, kept), static_cast<int>(pairs.size()));
    for (int trial = 0; trial < 5; ++trial) {
      Eigen::VectorXd x(static_cast<Eigen::Index>(kept.size()));
      for (Eigen::Index k = 0; k < x.size(); ++k) x(k) = n01(rng);
      double sum = 0;
      for (const auto& [a, b] : pairs) sum += (x(a) - x(b)) * (x(a) - x(b));
      EXPECT_NEAR(x.dot(G * x), sum, 1e-10 * std::max(1.0, sum)) << "drop " << drop;
    }
  }
}

TEST(SmoothnessGram, DroppedTexelsCoupleNothing) {
  const EnvGrid g{4, 8};
  // Drop the bottom row, one column of row 1 and a texel in row 0 so that
  // the azimuth wrap of row 0 is broken too.
  std::vector<int> kept;
  std::set<int> dropped;
  for (int c = 0; c < g.width; ++c) dropped.insert(g.Index(3, c));
  dropped.insert(g.Index(1, 4));
  dropped.insert(g.Index(0, 7));
  for (int t = 0; t < g.size(); ++t)
    if (!dropped.count(t)) kept.push_back(t);
  const Eigen::MatrixXd G = SmoothnessGram(g, kept);
  const auto n = static_cast<Eigen::Index>(kept.size());
  ASSERT_EQ(G.rows(), n);
  ASSERT_EQ(G.cols(), n);
  const auto pairs = KeptPairs(g, kept);
  std::set<std::pair<int, int>> pair_set(pairs.begin(), pairs.end());
  // Off-diagonals: -1 exactly for kept neighbour pairs, 0 otherwise.
  for (Eigen::Index a = 0; a < n; ++a)
    for (Eigen::Index b = 0; b < n; ++b) {
      if (a == b) continue;
      const bool neighbours =
          pair_set.count({static_cast<int>(std::min(a, b)), static_cast<int>(std::max(a, b))}) > 0;
      EXPECT_EQ(G(a, b), neighbours ? -1.0 : 0.0) << "texels " << kept[a] << " and " << kept[b];
    }
  EXPECT_EQ((G - ReferenceLaplacian(static_cast<int>(n), pairs)).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_NEAR(G.rowwise().sum().cwiseAbs().maxCoeff(), 0.0, 1e-14);
  // Specific consequences: (0,6) no longer couples to (0,7) and (0,0) no
  // longer wraps to (0,7); (2,c) has no south neighbour.
  auto pos = [&](int r, int c) {
    return static_cast<Eigen::Index>(std::find(kept.begin(), kept.end(), g.Index(r, c)) - kept.begin());
  };
  EXPECT_EQ(G(pos(0, 0), pos(0, 0)), 2.0);  // east (0,1) and south (1,0) only
  EXPECT_EQ(G(pos(0, 6), pos(0, 6)), 2.0);  // west (0,5) and south (1,6)
  EXPECT_EQ(G(pos(2, 0), pos(2, 0)), 3.0);  // east, west, north
  EXPECT_EQ(G(pos(2, 4), pos(2, 4)), 2.0);  // east, west (north (1,4) dropped)
  // Edge count = full count minus the removed edges.
  // Full: 56. Bottom row: 8 east + 8 south (from row 2) = 16. (1,4): 2 east/west + north + south = 4.
  // (0,7): east/west 2 + south 1 = 3. No removed edge is counted twice.
  EXPECT_EQ(SmoothnessEdgeCount(g, kept), 56 - 16 - 4 - 3);
}

TEST(SmoothnessGram, IndicesFollowTheOrderOfKeptTexels) {
  const EnvGrid g{4, 8};
  std::vector<int> kept;
  for (int t = 0; t < g.size(); ++t)
    if (t % 3 != 0) kept.push_back(t);
  std::vector<int> shuffled = kept;
  std::mt19937 rng(9);
  std::shuffle(shuffled.begin(), shuffled.end(), rng);
  const Eigen::MatrixXd G = SmoothnessGram(g, kept);
  const Eigen::MatrixXd Gs = SmoothnessGram(g, shuffled);
  for (size_t a = 0; a < kept.size(); ++a)
    for (size_t b = 0; b < kept.size(); ++b) {
      const auto sa = std::find(shuffled.begin(), shuffled.end(), kept[a]) - shuffled.begin();
      const auto sb = std::find(shuffled.begin(), shuffled.end(), kept[b]) - shuffled.begin();
      EXPECT_EQ(G(a, b), Gs(sa, sb));
    }
  EXPECT_EQ(SmoothnessEdgeCount(g, kept), SmoothnessEdgeCount(g, shuffled));
}

TEST(SmoothnessGram, DefaultGridEdgeCountAndEmptyKeep) {
  const EnvGrid g;  // 32 x 64
  EXPECT_EQ(SmoothnessEdgeCount(g, AllTexels(g)), 32 * 64 + 31 * 64);
  EXPECT_EQ(SmoothnessEdgeCount(g, {}), 0);
  EXPECT_EQ(SmoothnessGram(g, {}).size(), 0);
  // A single kept texel has no neighbours.
  const Eigen::MatrixXd one = SmoothnessGram(g, {g.Index(10, 20)});
  ASSERT_EQ(one.rows(), 1);
  EXPECT_EQ(one(0, 0), 0.0);
}

}  // namespace
}  // namespace umbra
