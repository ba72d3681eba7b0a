/* WAcrobotWheelErrors as a native model (model_api.h), Co-Simulation only.
 *
 * The wheel's tracking errors of result.csv (scenarios/results.py), with the timing of
 * fmu_src/slaves/wacrobot_wheel_errors_fmu.py: direct feedthrough, the outputs are functions of
 * the current inputs and the plant's wheel radius l1 whenever they are read; doStep changes
 * nothing. The closed-loop FMU (wacrobot export-closed-loop) wires it to the plant's x and
 * omega1 and the reference source's x_ref and v_ref.
 */
#include <math.h>

#define WAC_VARIABLE_TABLE
#include "WAcrobotWheelErrors_variables.h"
#include "wacrobot_guid.h"

/* x_error = x - x_ref, v_error = l1 omega1 - v_ref (the same roundings as result.csv's). */
static void update_outputs(WacInstance *inst)
{
    double *r = wac_real(inst);
    r[VR_x_error] = r[VR_x] - r[VR_x_ref];
    r[VR_v_error] = r[VR_l1] * r[VR_omega1] - r[VR_v_ref];
}

static WacStatus initialize(WacInstance *inst)
{
    /* plant.ParameterSpec.check of l1: finite and positive, the plant's messages */
    double l1 = wac_real(inst)[VR_l1];
    if (!isfinite(l1)) {
        wac_log(inst, WAC_ERROR, "invalid parameters: parameter l1 = %g is not finite", l1);
        return WAC_ERROR;
    }
    if (!(l1 > 0.0)) {
        wac_log(inst, WAC_ERROR, "invalid parameters: parameter l1 = %.17g m must be "
                "positive", l1);
        return WAC_ERROR;
    }
    update_outputs(inst);
    return WAC_OK;
}

static WacStatus initial_outputs(WacInstance *inst)
{
    update_outputs(inst);
    return WAC_OK;
}

static WacStatus do_step(WacInstance *inst, double t, double h)
{
    (void)t;
    (void)h;
    update_outputs(inst);
    return WAC_OK;
}

const WacModel wac_model = {
    .model_identifier = "WAcrobotWheelErrors",
    .guid = WAC_GUID,
    .variables = wac_variables,
    .n_variables = WAC_N_VARIABLES,
    .data_size = 0,
    .has_cs = 1,
    .has_me = 0,
    .n_states = 0,
    .n_event_indicators = 0,
    .initialize = initialize,
    .initial_outputs = initial_outputs,
    .do_step = do_step,
    .update_outputs = update_outputs,
    .cs_direct_feedthrough = 1,
};
