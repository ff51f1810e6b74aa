// `umbra synth`, `render` and `assets`: frames from the model's own transport
// or the independent path tracer, and the assets they are made from.
// Setup errors are exceptions (caught and printed by RunUmbra, cli/commands.h).
#pragma once

#include <functional>

namespace CLI {
class App;
}  // namespace CLI

namespace umbra {

// Register the subcommands on `app`; when one is chosen, its callback sets
// `run` (which must outlive the parse) to the command.
void AddRenderCommands(CLI::App& app, std::function<int()>& run);

}  // namespace umbra
