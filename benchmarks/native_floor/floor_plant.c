/* Do-nothing model with the WAcrobotPlant interface (see floor_model.inc). */
#define WAC_VARIABLE_TABLE
#include "WAcrobotPlant_variables.h"
#include "wacrobot_guid.h"
#define FLOOR_IDENTIFIER "WAcrobotPlant"
#include "floor_model.inc"
