// Must not compile: estimator/ is pure compute and may not see io/.
#include "io/config_error.h"
