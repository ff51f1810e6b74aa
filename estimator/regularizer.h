// The smoothness prior on kept texels: D holds first differences between
// 4-neighbouring texels that are both kept (azimuth wraps around), so D^T D
// is the graph Laplacian of the kept texels. Dropped texels couple nothing.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "estimator/equirect.h"

namespace umbra {

// D^T D: [kept x kept] dense double, indices into `kept_texels`.
Eigen::MatrixXd SmoothnessGram(const EnvGrid& grid, const std::vector<int>& kept_texels);
// Number of neighbour pairs (rows of D) among the kept texels.
int SmoothnessEdgeCount(const EnvGrid& grid, const std::vector<int>& kept_texels);

}  // namespace umbra
