#include "estimator/neighbourhood.h"

#include <cstddef>

namespace umbra {

void BoxSum3x3(const std::vector<double>& value, const std::vector<double>& weight, int width, int height,
               std::vector<double>* value_sum, std::vector<double>* weight_sum) {
  value_sum->clear();
  weight_sum->clear();
  if (width < 1 || height < 1) return;
  const auto size = static_cast<size_t>(width) * static_cast<size_t>(height);
  if (value.size() != size || weight.size() != size) return;
  value_sum->assign(size, 0.0);
  weight_sum->assign(size, 0.0);
  for (int v = 0; v < height; ++v)
    for (int u = 0; u < width; ++u) {
      double s = 0, n = 0;
      for (int dv = -1; dv <= 1; ++dv)
        for (int du = -1; du <= 1; ++du) {
          const int uu = u + du, vv = v + dv;
          if (uu < 0 || vv < 0 || uu >= width || vv >= height) continue;
          const auto q = static_cast<size_t>(vv) * static_cast<size_t>(width) + static_cast<size_t>(uu);
          s += value[q];
          n += weight[q];
        }
      const auto p = static_cast<size_t>(v) * static_cast<size_t>(width) + static_cast<size_t>(u);
      (*value_sum)[p] = s;
      (*weight_sum)[p] = n;
    }
}

}  // namespace umbra
