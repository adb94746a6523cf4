/* InertiaWheelPendulumClosedLoop: the plant inside the continuous current-cycle
 * feedback loop.  Variables are generated from
 * fmu/spec/InertiaWheelPendulumClosedLoop.toml into model_variables.h. */
#ifndef CONFIG_H
#define CONFIG_H

#include "model_variables.h"

#define MAX_INPUT_DERIVATIVE_ORDER 2

#endif
