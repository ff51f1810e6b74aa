// Must compile: the daemon sees its own headers and those of io/ and estimator/.
#include "daemon/logging.h"
#include "estimator/conventions.h"
#include "io/config_error.h"
