// The `umbra` command: thin; the subcommand table is in cli/commands.cc, the commands in the libraries.
#include <string>
#include <vector>

#include "cli/commands.h"

int main(int argc, char** argv) { return umbra::RunUmbra(std::vector<std::string>(argv, argv + argc)); }
