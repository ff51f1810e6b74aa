// Must not compile: the daemon may not see the `umbra` CLI.
#include "cli/commands.h"
