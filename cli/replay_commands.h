// `umbra replay`: umbrad's pipeline over a recording (cli/replay.h).
// Setup errors are exceptions (caught and printed by RunUmbra, cli/commands.h).
#pragma once

#include <functional>

namespace CLI {
class App;
}  // namespace CLI

namespace umbra {

// Register the subcommands on `app`; when one is chosen, its callback sets
// `run` (which must outlive the parse) to the command.
void AddReplayCommands(CLI::App& app, std::function<int()>& run);

}  // namespace umbra
