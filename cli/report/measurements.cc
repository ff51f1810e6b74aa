#include "cli/report/measurements.h"

namespace umbra::report {

ModelFacts FactsOf(const LoadedModel& lm) {
  const Model& model = lm.model;
  ModelFacts f;
  f.scene_path = lm.scene_path;
  f.env_height = model.transport.grid.height;
  f.env_width = model.transport.grid.width;
  f.image_width = model.transport.image_width;
  f.image_height = model.transport.image_height;
  f.kept_texels = model.kept_texels();
  f.kept_pixels = model.kept_pixels();
  f.samples_per_texel = lm.scene.model.samples_per_texel;
  f.regularization = model.regularization;
  f.condition_estimate = model.ConditionEstimate();
  return f;
}

void WriteText(const std::string& path, const std::string& text) { WriteFileAtomically(path, text.data(), text.size()); }

const SolverRun* FindRun(const Report& r, const std::string& label) {
  for (const SolverRun& run : r.runs)
    if (run.label == label) return &run;
  return nullptr;
}

}  // namespace umbra::report
