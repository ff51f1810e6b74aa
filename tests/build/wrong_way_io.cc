// Must not compile: io/ may not see the daemon.
#include "daemon/logging.h"
