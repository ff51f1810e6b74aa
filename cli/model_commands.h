// `umbra build`, `inspect`, `diff`, `estimate` and `compare`: making a model,
// looking into it, solving frames with it and scoring what it estimated.
// Setup errors are exceptions (caught and printed by RunUmbra, cli/commands.h).
#pragma once

#include <functional>

namespace CLI {
class App;
}  // namespace CLI

namespace umbra {

// Register the subcommands on `app`; when one is chosen, its callback sets
// `run` (which must outlive the parse) to the command.
// AddModelCommands: build, inspect, diff, estimate; AddCompareCommand: compare
// (separate so that `umbra --help` keeps listing it after the render family).
void AddModelCommands(CLI::App& app, std::function<int()>& run);
void AddCompareCommand(CLI::App& app, std::function<int()>& run);

}  // namespace umbra
