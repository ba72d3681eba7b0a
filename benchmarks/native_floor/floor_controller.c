/* Do-nothing model with the WAcrobotController interface (see floor_model.inc). */
#define WAC_VARIABLE_TABLE
#include "WAcrobotController_variables.h"
#include "wacrobot_guid.h"
#define FLOOR_IDENTIFIER "WAcrobotController"
#include "floor_model.inc"
