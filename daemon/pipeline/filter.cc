#include "daemon/pipeline/filter.h"

#include <utility>

namespace umbra {

FilterStage::FilterStage(const Model& model, double smoothing_deg, const FilterOptions& options)
    : smoothing_(SphereSmoothing(model.transport.grid, model.transport.kept_texels, smoothing_deg)),
      noise_(model, smoothing_),
      filter_(options) {}

void FilterStage::SetVariances(Eigen::VectorXd var_frame, Eigen::VectorXd var_common) {
  var_frame_ = std::move(var_frame);
  var_common_ = std::move(var_common);
}

Eigen::VectorXd FilterStage::Update(const Eigen::VectorXd& luminance) {
  Eigen::VectorXd d = smoothing_ * luminance;
  filter_.Update(d, var_frame_, var_common_);
  return d;
}

}  // namespace umbra
