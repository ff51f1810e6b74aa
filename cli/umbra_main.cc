// The `umbra` command: thin; everything lives in daemon/commands.cc and the libraries.
#include <string>
#include <vector>

#include "cli/commands.h"

int main(int argc, char** argv) { return umbra::RunUmbra(std::vector<std::string>(argv, argv + argc)); }
