/* WAcrobotPlant as a native model (model_api.h): Co-Simulation and Model Exchange.
 *
 * The equations are the generated wac_derivatives (from plant/); this file only adapts them,
 * as fmu_src/slaves/wacrobot_plant_fmu.py does for the Python flavour:
 *  - CS: inputs held over the step, equal RK4 substeps <= max_substep, written exactly like
 *    plant/integrate.py (same operation order), so both flavours agree to rounding;
 *  - ME: the six states and their derivatives (der(theta1) ... der(omega3)); the host integrates;
 *  - directional derivatives from the generated Jacobians.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#define WAC_VARIABLE_TABLE
#include "WAcrobotPlant_variables.h"
#include "wacrobot_equations.h"
#include "wacrobot_guid.h"

static const unsigned PARAM_VR[WAC_N_PARAMETERS] = {
    VR_m1, VR_m2, VR_m3, VR_l1, VR_l2, VR_l3, VR_lc2, VR_lc3, VR_I1, VR_I2, VR_I3, VR_g};
static const unsigned STATE_VR[WAC_N_STATES] = {
    VR_theta1, VR_theta2, VR_theta3, VR_omega1, VR_omega2, VR_omega3};
static const unsigned START_VR[WAC_N_STATES] = {
    VR_theta1_start, VR_theta2_start, VR_theta3_start,
    VR_omega1_start, VR_omega2_start, VR_omega3_start};
static const unsigned DER_VR[WAC_N_STATES] = {
    VR_der_theta1, VR_der_theta2, VR_der_theta3, VR_der_omega1, VR_der_omega2, VR_der_omega3};

/* The saved part of an instance: the state and the parameters in use (copied at init). */
typedef struct {
    double x[WAC_N_STATES];
    double p[WAC_N_PARAMETERS];
    int wheel_reaction;
} PlantData;

static PlantData *plant(WacInstance *inst) { return (PlantData *)wac_data(inst); }

/* plant.WAcrobotParameters and plant.check_max_substep: the generated checks (codegen, from
 * plant.PARAMETERS and the plant's messages); the message names the parameter and its value. */
static WacStatus check_parameters(WacInstance *inst, int report)
{
    const double *r = wac_real(inst);
    double p[WAC_N_PARAMETERS];
    char msg[256] = "";
    for (int i = 0; i < WAC_N_PARAMETERS; i++)
        p[i] = r[PARAM_VR[i]];
    if (wac_check_parameters(p, msg, sizeof msg) == 0
            && wac_check_max_substep(r[VR_max_substep], msg, sizeof msg) == 0)
        return WAC_OK;
    if (report)
        wac_log(inst, WAC_ERROR, "invalid parameters: %s", msg);
    return WAC_ERROR;
}

/* Outputs from the state (the Python slave's _publish). */
static void publish(WacInstance *inst)
{
    PlantData *d = plant(inst);
    double *r = wac_real(inst);
    for (int i = 0; i < WAC_N_STATES; i++)
        r[STATE_VR[i]] = d->x[i];
    r[VR_theta3_abs] = wac_theta3_abs(d->x);
    r[VR_x] = wac_position(d->p, d->x);
    r[VR_energy] = wac_energy(d->p, d->x);
}

static void load(WacInstance *inst)
{
    PlantData *d = plant(inst);
    const double *r = wac_real(inst);
    for (int i = 0; i < WAC_N_PARAMETERS; i++)
        d->p[i] = r[PARAM_VR[i]];
    d->wheel_reaction = wac_int(inst)[VR_wheel_reaction] != 0;
    for (int i = 0; i < WAC_N_STATES; i++)
        d->x[i] = r[START_VR[i]];
}

static WacStatus initialize(WacInstance *inst)
{
    if (check_parameters(inst, 1) != WAC_OK)
        return WAC_ERROR;
    load(inst);
    publish(inst);
    return WAC_OK;
}

static WacStatus initial_outputs(WacInstance *inst)
{
    if (check_parameters(inst, 0) != WAC_OK)
        return WAC_WARNING;
    load(inst);
    publish(inst);
    return WAC_OK;
}

/* A restored FMU state: the parameters in use (data block) must be the valid parameter
 * values the state reports, and the state finite; otherwise the bytes were tampered with
 * (or come from another build) and would simulate something else than getReal shows. */
static WacStatus restored(WacInstance *inst)
{
    if (!wac_is_initialized(inst))
        return WAC_OK;
    if (check_parameters(inst, 0) != WAC_OK) {
        wac_log(inst, WAC_ERROR, "FMU state refused: it holds invalid parameters");
        return check_parameters(inst, 1);
    }
    const PlantData *d = plant(inst);
    const double *r = wac_real(inst);
    int consistent = d->wheel_reaction == (wac_int(inst)[VR_wheel_reaction] != 0);
    for (int i = 0; i < WAC_N_PARAMETERS; i++)
        consistent = consistent && d->p[i] == r[PARAM_VR[i]];
    for (int i = 0; i < WAC_N_STATES; i++)   /* (ME outputs follow the states lazily) */
        consistent = consistent && isfinite(d->x[i]);
    if (!consistent) {
        wac_log(inst, WAC_ERROR, "FMU state refused: its model data do not match its "
                "parameter and state values (tampered or foreign bytes)");
        return WAC_ERROR;
    }
    return WAC_OK;
}

/* plant.integrate.rk4_step, same operation order. */
static void rk4_step(const PlantData *d, const double x[6], const double u[2], double h,
                     double out[6])
{
    double a[6], b[6], c[6], e[6], y[6];
    const double h2 = 0.5 * h;
    wac_derivatives(d->p, d->wheel_reaction, x, u, a);
    for (int i = 0; i < 6; i++)
        y[i] = x[i] + h2 * a[i];
    wac_derivatives(d->p, d->wheel_reaction, y, u, b);
    for (int i = 0; i < 6; i++)
        y[i] = x[i] + h2 * b[i];
    wac_derivatives(d->p, d->wheel_reaction, y, u, c);
    for (int i = 0; i < 6; i++)
        y[i] = x[i] + h * c[i];
    wac_derivatives(d->p, d->wheel_reaction, y, u, e);
    const double h6 = h / 6.0;
    for (int i = 0; i < 6; i++)
        out[i] = x[i] + h6 * (a[i] + 2.0 * (b[i] + c[i]) + e[i]);
}

/* plant.integrate.substep_count */
static double substep_count(double step, double max_substep)
{
    const double n = ceil(step / max_substep - 1e-9);
    return n < 1.0 ? 1.0 : n;
}

static WacStatus do_step(WacInstance *inst, double t, double h)
{
    PlantData *d = plant(inst);
    const double *r = wac_real(inst);
    const double u[2] = {r[VR_tau1], r[VR_tau2]};
    double x[6], next[6];
    const double n = substep_count(h, r[VR_max_substep]);
    if (n > WAC_MAX_SUBSTEPS) {
        /* Refused before any work (doStep(t, 1e300) would plan ~1e303 substeps). */
        wac_log(inst, WAC_ERROR, "step from t = %.17g s refused: communication step %g s needs "
                "%.3g substeps of at most %g s; the limit is %d per step (at most %g s): use "
                "shorter communication steps", t, h, n, r[VR_max_substep], WAC_MAX_SUBSTEPS,
                WAC_MAX_SUBSTEPS * r[VR_max_substep]);
        return WAC_DISCARD;
    }
    memcpy(x, d->x, sizeof x);
    if (n == 1.0) {
        rk4_step(d, x, u, h, next);
        memcpy(x, next, sizeof x);
    } else {
        const double sub = h / n;
        for (double k = 0; k < n; k += 1.0) {
            rk4_step(d, x, u, sub, next);
            memcpy(x, next, sizeof x);
        }
    }
    /* A finite but huge state can still overflow the energy: an OK step has finite outputs. */
    int finite = isfinite(wac_energy(d->p, x)) && isfinite(wac_position(d->p, x));
    for (int i = 0; i < 6; i++)
        finite = finite && isfinite(x[i]);
    if (!finite) {
        wac_log(inst, WAC_ERROR, "state or energy became non-finite during the step from t = "
                "%.17g s (tau1 = %.17g N.m, tau2 = %.17g N.m); step refused, last good state "
                "kept", t, u[0], u[1]);
        return WAC_DISCARD;
    }
    memcpy(d->x, x, sizeof x);
    publish(inst);
    return WAC_OK;
}

/* -- Model Exchange ------------------------------------------------------------------------ */
static void get_states(WacInstance *inst, double x[])
{
    memcpy(x, plant(inst)->x, sizeof plant(inst)->x);
}

static void set_states(WacInstance *inst, const double x[])
{
    memcpy(plant(inst)->x, x, sizeof plant(inst)->x);
}

static WacStatus derivatives(WacInstance *inst, double t, double dx[])
{
    (void)t;
    PlantData *d = plant(inst);
    const double *r = wac_real(inst);
    const double u[2] = {r[VR_tau1], r[VR_tau2]};
    wac_derivatives(d->p, d->wheel_reaction, d->x, u, dx);
    for (int i = 0; i < 6; i++) {
        if (!isfinite(dx[i])) {
            wac_log(inst, WAC_ERROR, "derivatives are not finite at this state (tau1 = %.17g "
                    "N.m, tau2 = %.17g N.m)", u[0], u[1]);
            return WAC_DISCARD;
        }
    }
    return WAC_OK;
}

static void update_outputs(WacInstance *inst)
{
    PlantData *d = plant(inst);
    double *r = wac_real(inst);
    double dx[6];
    const double u[2] = {r[VR_tau1], r[VR_tau2]};
    publish(inst);
    wac_derivatives(d->p, d->wheel_reaction, d->x, u, dx);
    for (int i = 0; i < 6; i++)
        r[DER_VR[i]] = dx[i];
}

/* Index of `vr` among the knowns (states 0..5, inputs 6..7), or -1. */
static int known_index(unsigned vr)
{
    for (int i = 0; i < 6; i++)
        if (STATE_VR[i] == vr)
            return i;
    if (vr == VR_tau1)
        return 6;
    if (vr == VR_tau2)
        return 7;
    return -1;
}

static WacStatus directional_derivative(WacInstance *inst, const unsigned vr_unknown[],
                                        size_t n_unknown, const unsigned vr_known[],
                                        size_t n_known, const double dv_known[],
                                        double dv_unknown[])
{
    PlantData *d = plant(inst);
    const double *r = wac_real(inst);
    const double u[2] = {r[VR_tau1], r[VR_tau2]};
    double A[36], B[12], dE[6], seed[8] = {0};
    for (size_t k = 0; k < n_known; k++) {
        const int j = known_index(vr_known[k]);
        if (j < 0) {
            wac_log(inst, WAC_ERROR, "%s is not a known (states theta1..omega3 and inputs "
                    "tau1, tau2 are)", wac_variables[vr_known[k]].name);
            return WAC_ERROR;
        }
        seed[j] += dv_known[k];
    }
    wac_jacobians(d->p, d->wheel_reaction, d->x, u, A, B);
    wac_energy_gradient(d->p, d->x, dE);
    for (size_t k = 0; k < n_unknown; k++) {
        const unsigned vr = vr_unknown[k];
        double v = 0.0;
        int found = 0;
        for (int i = 0; i < 6 && !found; i++) {
            if (vr == DER_VR[i]) {
                for (int j = 0; j < 6; j++)
                    v += A[6 * i + j] * seed[j];
                v += B[2 * i] * seed[6] + B[2 * i + 1] * seed[7];
                found = 1;
            } else if (vr == STATE_VR[i]) {
                v = seed[i];
                found = 1;
            }
        }
        if (!found && vr == VR_theta3_abs) {
            v = seed[1] + seed[2];
            found = 1;
        } else if (!found && vr == VR_x) {
            v = d->p[WAC_P_l1] * seed[0];
            found = 1;
        } else if (!found && vr == VR_energy) {
            for (int j = 0; j < 6; j++)
                v += dE[j] * seed[j];
            found = 1;
        }
        if (!found) {
            wac_log(inst, WAC_ERROR, "%s is not an unknown (outputs and derivatives are)",
                    wac_variables[vr].name);
            return WAC_ERROR;
        }
        dv_unknown[k] = v;
    }
    return WAC_OK;
}

const WacModel wac_model = {
    .model_identifier = "WAcrobotPlant",
    .guid = WAC_GUID,
    .variables = wac_variables,
    .n_variables = WAC_N_VARIABLES,
    .data_size = sizeof(PlantData),
    .has_cs = 1,
    .has_me = 1,
    .n_states = WAC_N_STATES,
    .n_event_indicators = 0,
    .initialize = initialize,
    .initial_outputs = initial_outputs,
    .do_step = do_step,
    .get_states = get_states,
    .set_states = set_states,
    .derivatives = derivatives,
    .update_outputs = update_outputs,
    .directional_derivative = directional_derivative,
    .restored = restored,
    .free_cache = NULL,
};
