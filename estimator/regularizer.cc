#include "estimator/regularizer.h"

namespace umbra {
namespace {

template <typename Visit>
void ForEachEdge(const EnvGrid& grid, const std::vector<int>& kept_texels, Visit visit) {
  std::vector<int> position(grid.size(), -1);
  for (size_t k = 0; k < kept_texels.size(); ++k) position[kept_texels[k]] = static_cast<int>(k);
  for (int r = 0; r < grid.height; ++r)
    for (int c = 0; c < grid.width; ++c) {
      const int a = position[grid.Index(r, c)];
      if (a < 0) continue;
      // East neighbour (wraps at 2 pi) and south neighbour.
      const int east = position[grid.Index(r, (c + 1) % grid.width)];
      if (east >= 0 && east != a) visit(a, east);
      if (r + 1 < grid.height) {
        const int south = position[grid.Index(r + 1, c)];
        if (south >= 0) visit(a, south);
      }
    }
}

}  // namespace

Eigen::MatrixXd SmoothnessGram(const EnvGrid& grid, const std::vector<int>& kept_texels) {
  const auto n = static_cast<Eigen::Index>(kept_texels.size());
  Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(n, n);
  ForEachEdge(grid, kept_texels, [&](int a, int b) {
    gram(a, a) += 1;
    gram(b, b) += 1;
    gram(a, b) -= 1;
    gram(b, a) -= 1;
  });
  return gram;
}

int SmoothnessEdgeCount(const EnvGrid& grid, const std::vector<int>& kept_texels) {
  int count = 0;
  ForEachEdge(grid, kept_texels, [&](int, int) { ++count; });
  return count;
}

}  // namespace umbra
