// `umbra albedo MODEL FRAME... -o ALBEDO.exr`: the per-pixel albedo of a
// model built with white albedo, estimated from K >= 2 of the camera's own
// frames under different lightings (estimator/albedo.h, docs/ALBEDO.md).
// Writes the albedo as a model-image EXR (0 where no pixel is kept, a mask
// channel marking the fitted pixels) with a PNG preview, and optionally the
// model with A's rows scaled by it (--model-out), which every other command
// then uses like a built model. Setup errors are exceptions (caught and
// printed by RunUmbra, cli/commands.h).
#pragma once

#include <functional>

namespace CLI {
class App;
}  // namespace CLI

namespace umbra {

// Registers `albedo` on `app`; when chosen, its callback sets `run` (which
// must outlive the parse) to the command.
void AddAlbedoCommands(CLI::App& app, std::function<int()>& run);

}  // namespace umbra
