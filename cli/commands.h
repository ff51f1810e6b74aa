// The `umbra` command: a table of subcommand families (COLMAP's exe/colmap.cc
// pattern) in cli/commands.cc; each family (cli/model_commands.h,
// render_commands.h, setup_commands.h, replay_commands.h, and report) parses
// its options, builds the real objects from the libraries and runs them.
// Setup errors are exceptions caught in RunUmbra, which prints them and
// returns a non-zero exit code.
#pragma once

#include <string>
#include <vector>

namespace umbra {

// Runs `umbra` with argv-style arguments (argv[0] is the program name).
// Returns the process exit code: 0 ok, 1 error, 2 usage error.
int RunUmbra(const std::vector<std::string>& args);

}  // namespace umbra
