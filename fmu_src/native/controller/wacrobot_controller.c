/* WAcrobotController as a native model (model_api.h), Co-Simulation only.
 *
 * A thin adapter around controller_core.c, with the timing of
 * fmu_src/slaves/wacrobot_controller_fmu.py: the outputs are computed from the current inputs at
 * exitInitializationMode (and whenever the host reads them in initialisation mode) and at the
 * START of every doStep, and held until the next one; the arms' tracking errors (theta2_error ..
 * omega3_abs_error, as result.csv defines them) with them. The gain table is designed at
 * initialisation, and again only when a restored FMU state carries other parameters.
 *
 * The dynamic mode (Integer parameter mode = 2: u = u_ff - K(sigma)(x - x_plan) with the
 * inputs *_plan, tau1_ff, tau2_ff) is compiled in when the variable table has those variables
 * (the table is generated from the pythonfmu controller's declarations). The swing-up mode
 * (mode = 3, wac_ctrl_output_swingup) likewise when it has the gain inputs and the output
 * caught, the catch latch (a Real output, so the FMU state carries it).
 */
#include <stdio.h>
#include <string.h>

#define WAC_VARIABLE_TABLE
#include "WAcrobotController_variables.h"
#include "controller_core.h"
#include "wacrobot_guid.h"

static const unsigned DESIGN_VR[WAC_CTRL_NPARAM] = {
    VR_m1, VR_m2, VR_m3, VR_l1, VR_l2, VR_l3, VR_lc2, VR_lc3, VR_I1, VR_I2, VR_I3, VR_g};
static const unsigned STATE_VR[6] = {
    VR_theta1, VR_theta2, VR_theta3, VR_omega1, VR_omega2, VR_omega3};
static const unsigned Q_VR[6] = {VR_Q1, VR_Q2, VR_Q3, VR_Q4, VR_Q5, VR_Q6};
static const unsigned REFERENCE_VR[4] = {VR_x_ref, VR_v_ref, VR_arm_ref, VR_arm_rate_ref};
static const unsigned OUTPUT_VR[5] = {
    VR_tau1, VR_tau2, VR_theta2_ref, VR_theta3_abs_ref, VR_tau2_eq};
#ifdef VR_mode
static const unsigned PLAN_VR[6] = {
    VR_theta1_plan, VR_theta2_plan, VR_theta3_plan, VR_omega1_plan, VR_omega2_plan,
    VR_omega3_plan};
#endif
#ifdef VR_caught
/* One swing-up plan row (controller.swingup.SwingUpPlan.row): plan, feed-forward, gain. */
static const unsigned SWINGUP_ROW_VR[20] = {
    VR_theta1_plan, VR_theta2_plan, VR_theta3_plan, VR_omega1_plan, VR_omega2_plan,
    VR_omega3_plan, VR_tau1_ff, VR_tau2_ff, VR_K1_theta1, VR_K1_theta2, VR_K1_theta3,
    VR_K1_omega1, VR_K1_omega2, VR_K1_omega3, VR_K2_theta1, VR_K2_theta2, VR_K2_theta3,
    VR_K2_omega1, VR_K2_omega2, VR_K2_omega3};
static const double CATCH_ENTER[3] = WAC_SWINGUP_CATCH_ENTER;
static const double CATCH_LEAVE[3] = WAC_SWINGUP_CATCH_LEAVE;
#endif

/* The arms' tracking errors as result.csv defines them (controller.arm_tracking_errors): from
 * the measured state x, the reference outputs just computed and the rate references w2_ref,
 * w3_ref (the second arm's relative to the first; manifold or plan). */
static void update_errors(double *r, const double x[6], double w2_ref, double w3_ref)
{
    r[VR_theta2_error] = x[1] - r[VR_theta2_ref];
    r[VR_omega2_error] = x[4] - w2_ref;
    r[VR_theta3_abs_error] = (x[1] + x[2]) - r[VR_theta3_abs_ref];
    r[VR_omega3_abs_error] = (x[4] + x[5]) - (w2_ref + w3_ref);
}

/* The FMU's parameter values as the core's parameter set. */
static void read_parameters(WacInstance *inst, wac_ctrl_params *p)
{
    const double *r = wac_real(inst);
    const int *n = wac_int(inst);
    memset(p, 0, sizeof *p);
    for (int i = 0; i < WAC_CTRL_NPARAM; ++i) p->design[i] = r[DESIGN_VR[i]];
    p->wheel_reaction = n[VR_wheel_reaction] != 0;
    p->tracked_arm = n[VR_tracked_arm];
    for (int i = 0; i < 6; ++i) p->Q[i] = r[Q_VR[i]];
    p->R[0] = r[VR_R1];
    p->R[1] = r[VR_R2];
    p->schedule_min = r[VR_schedule_min];
    p->schedule_max = r[VR_schedule_max];
    p->schedule_points = n[VR_schedule_points];
    p->tau1_max = r[VR_tau1_max];
    p->tau2_max = r[VR_tau2_max];
}

/* The designed controller for the current parameters (designing it if they changed since the
 * last design), or NULL with the reason in msg. */
static wac_ctrl *controller(WacInstance *inst, char *msg, size_t size)
{
    wac_ctrl **cache = (wac_ctrl **)wac_cache(inst);
    wac_ctrl_params p;
#ifdef VR_mode
    int mode = wac_int(inst)[VR_mode];   /* checked first, as the pythonfmu controller does */
    if (!WAC_MODE_VALID(mode)) {
        snprintf(msg, size, "mode = %d is invalid: use " WAC_MODE_CHOICES, mode);
        return NULL;
    }
#endif
    read_parameters(inst, &p);
    if (!*cache) {
        *cache = wac_ctrl_create();
        if (!*cache) {
            snprintf(msg, size, "out of memory");
            return NULL;
        }
    }
    if ((*cache)->ready && wac_ctrl_same_params(&(*cache)->params, &p)) return *cache;
    return wac_ctrl_design(*cache, &p, msg, size) == WAC_CTRL_OK ? *cache : NULL;
}

/* Outputs from the current inputs; 0, or -1 with the reason in msg (outputs kept). */
static int update_outputs(WacInstance *inst, const wac_ctrl *ctrl, char *msg, size_t size)
{
    double *r = wac_real(inst);
    double x[6], refs[4], out[5];
    for (int i = 0; i < 6; ++i) x[i] = r[STATE_VR[i]];
    for (int i = 0; i < 4; ++i) refs[i] = r[REFERENCE_VR[i]];
#ifdef VR_caught
    if (wac_int(inst)[VR_mode] == WAC_MODE_SWING_UP) {
        double row[20];
        int caught = r[VR_caught] > 0.5;
        for (int i = 0; i < 20; ++i) row[i] = r[SWINGUP_ROW_VR[i]];
        if (wac_ctrl_output_swingup(ctrl, x, row, refs[0], CATCH_ENTER, CATCH_LEAVE, &caught,
                                    out, msg, size) != WAC_CTRL_OK)
            return -1;
        for (int i = 0; i < 5; ++i) r[OUTPUT_VR[i]] = out[i];
        r[VR_caught] = caught ? 1.0 : 0.0;
        update_errors(r, x, r[VR_omega2_plan], r[VR_omega3_plan]);
        return 0;
    }
#endif
#ifdef VR_mode
    if (wac_int(inst)[VR_mode] == WAC_MODE_DYNAMIC) {
        double plan[6], u_ff[2] = {r[VR_tau1_ff], r[VR_tau2_ff]};
        for (int i = 0; i < 6; ++i) plan[i] = r[PLAN_VR[i]];
        if (wac_ctrl_output_dynamic(ctrl, x, plan, u_ff, refs[2], out, msg, size) != WAC_CTRL_OK)
            return -1;
        for (int i = 0; i < 5; ++i) r[OUTPUT_VR[i]] = out[i];
        update_errors(r, x, plan[4], plan[5]);
        return 0;
    }
#endif
    if (wac_ctrl_output(ctrl, x, refs, out, msg, size) != WAC_CTRL_OK) return -1;
    double state_ref[6], ref[3];   /* the rate references (feasible: the law just used them) */
    wac_ctrl_reference(ctrl, refs[0], refs[1], refs[2], refs[3], state_ref, ref, msg, size);
    for (int i = 0; i < 5; ++i) r[OUTPUT_VR[i]] = out[i];
    update_errors(r, x, state_ref[4], state_ref[5]);
    return 0;
}

static WacStatus initialize(WacInstance *inst)
{
    char msg[WAC_CTRL_MESSAGE];
    const wac_ctrl *ctrl = controller(inst, msg, sizeof msg);
    if (!ctrl) {
        wac_log(inst, WAC_ERROR, "invalid parameters: %s", msg);
        return WAC_ERROR;
    }
    if (update_outputs(inst, ctrl, msg, sizeof msg) != 0) {
        wac_log(inst, WAC_ERROR, "initial reference refused: %s", msg);
        return WAC_ERROR;
    }
    return WAC_OK;
}

static WacStatus initial_outputs(WacInstance *inst)
{
    /* Parameters may be half-set here; the verdict comes at exitInitializationMode. */
    char msg[WAC_CTRL_MESSAGE];
    const wac_ctrl *ctrl = controller(inst, msg, sizeof msg);
    if (!ctrl || update_outputs(inst, ctrl, msg, sizeof msg) != 0) {
        wac_log(inst, WAC_WARNING, "initial outputs not available yet: %s", msg);
        return WAC_WARNING;
    }
    return WAC_OK;
}

static WacStatus do_step(WacInstance *inst, double t, double h)
{
    (void)h;
    char msg[WAC_CTRL_MESSAGE];
    const wac_ctrl *ctrl = *(wac_ctrl **)wac_cache(inst);
    if (!ctrl || !ctrl->ready) {   /* cannot happen after a successful initialize() */
        wac_log(inst, WAC_ERROR, "t = %.9g s: no gain table (initialisation failed)", t);
        return WAC_DISCARD;
    }
    if (update_outputs(inst, ctrl, msg, sizeof msg) != 0) {
        wac_log(inst, WAC_ERROR, "t = %.9g s: reference refused, outputs kept: %s", t, msg);
        return WAC_DISCARD;
    }
    return WAC_OK;
}

static WacStatus restored(WacInstance *inst)
{
    /* A restored state may come from another instance: redesign if its parameters differ. */
    if (!wac_is_initialized(inst)) return WAC_OK;
    char msg[WAC_CTRL_MESSAGE];
    if (!controller(inst, msg, sizeof msg)) {
        wac_log(inst, WAC_ERROR, "restored FMU state has invalid parameters: %s", msg);
        return WAC_ERROR;
    }
    return WAC_OK;
}

static void free_cache(WacInstance *inst)
{
    wac_ctrl **cache = (wac_ctrl **)wac_cache(inst);
    wac_ctrl_destroy(*cache);
    *cache = NULL;
}

const WacModel wac_model = {
    .model_identifier = "WAcrobotController",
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
    .restored = restored,
    .free_cache = free_cache,
    /* The gain table is designed anew only when the design inputs differ (controller()). */
    .keep_cache_on_reset = 1,
};
