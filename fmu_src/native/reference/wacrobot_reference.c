/* WAcrobotReference as a native model (model_api.h), Co-Simulation only.
 *
 * The two LSPB trajectories of controller/trajectory.py (same formulas, same operation order,
 * same validation messages) with the timing of fmu_src/slaves/wacrobot_reference_fmu.py: the
 * outputs hold r(t_start) from initialisation mode on and r(t + h) after doStep(t, h).
 */
#include <math.h>
#include <stdio.h>

#define WAC_VARIABLE_TABLE
#include "WAcrobotReference_variables.h"
#include "wacrobot_guid.h"

typedef struct {
    double start, end, t0, duration, blend, velocity, acceleration;
} Lspb;

typedef struct {
    Lspb profile[2];   /* wheel, arm */
} ReferenceData;

/* (prefix, parameter references start/end/t0/duration/blend, output position/velocity). */
static const struct {
    const char *prefix;
    unsigned par[5];
    unsigned pos, vel;
} TRAJ[2] = {
    {"wheel", {VR_wheel_start, VR_wheel_end, VR_wheel_t0, VR_wheel_duration, VR_wheel_blend},
     VR_x_ref, VR_v_ref},
    {"arm", {VR_arm_start, VR_arm_end, VR_arm_t0, VR_arm_duration, VR_arm_blend},
     VR_arm_ref, VR_arm_rate_ref},
};

/* controller.trajectory.LSPB.__init__; returns 0 or writes why not into msg. */
static int lspb_build(Lspb *p, const double v[5], char *msg, size_t n)
{
    static const char *names[5] = {"start", "end", "t0", "duration", "blend"};
    for (int i = 0; i < 5; i++) {
        if (!isfinite(v[i])) {
            snprintf(msg, n, "LSPB %s = %g must be finite", names[i], v[i]);
            return -1;
        }
    }
    p->start = v[0];
    p->end = v[1];
    p->t0 = v[2];
    p->duration = v[3];
    p->blend = v[4];
    if (p->duration <= 0.0) {
        snprintf(msg, n, "LSPB duration = %.17g s must be positive", p->duration);
        return -1;
    }
    if (p->blend <= 0.0) {
        snprintf(msg, n, "LSPB blend = %.17g s must be positive (0 < blend <= duration/2 = %g s)",
                 p->blend, p->duration / 2);
        return -1;
    }
    if (p->blend > 0.5 * p->duration * (1.0 + 1e-12)) {
        snprintf(msg, n, "LSPB blend = %.17g s is longer than half the duration (%g s): the "
                 "blends would overlap", p->blend, p->duration / 2);
        return -1;
    }
    if (p->blend > 0.5 * p->duration)
        p->blend = 0.5 * p->duration;
    p->velocity = (p->end - p->start) / (p->duration - p->blend);
    p->acceleration = p->velocity / p->blend;
    return 0;
}

/* controller.trajectory.LSPB._scalar (position and velocity). */
static void lspb_eval(const Lspb *p, double t, double *pos, double *vel)
{
    const double s = t - p->t0, b = p->blend, T = p->duration, a = p->acceleration,
                 V = p->velocity;
    if (s <= 0.0) {
        *pos = p->start;
        *vel = 0.0;
    } else if (s >= T) {
        *pos = p->end;
        *vel = 0.0;
    } else if (s < b) {
        *pos = p->start + 0.5 * a * s * s;
        *vel = a * s;
    } else if (s <= T - b) {
        *pos = p->start + V * (s - 0.5 * b);
        *vel = V;
    } else {
        const double r = T - s;
        *pos = p->end - 0.5 * a * r * r;
        *vel = a * r;
    }
}

static WacStatus build(WacInstance *inst, int report)
{
    ReferenceData *d = wac_data(inst);
    const double *r = wac_real(inst);
    for (int k = 0; k < 2; k++) {
        double v[5];
        char msg[200];
        for (int i = 0; i < 5; i++)
            v[i] = r[TRAJ[k].par[i]];
        if (lspb_build(&d->profile[k], v, msg, sizeof msg) != 0) {
            if (report)
                wac_log(inst, WAC_ERROR, "%s: invalid parameters: %s trajectory (%s_start, "
                        "%s_end, %s_t0, %s_duration, %s_blend): %s", wac_instance_name(inst),
                        TRAJ[k].prefix, TRAJ[k].prefix, TRAJ[k].prefix, TRAJ[k].prefix,
                        TRAJ[k].prefix, TRAJ[k].prefix, msg);
            return WAC_ERROR;
        }
    }
    return WAC_OK;
}

static void publish(WacInstance *inst, double t)
{
    ReferenceData *d = wac_data(inst);
    double *r = wac_real(inst);
    for (int k = 0; k < 2; k++)
        lspb_eval(&d->profile[k], t, &r[TRAJ[k].pos], &r[TRAJ[k].vel]);
}

static WacStatus initialize(WacInstance *inst)
{
    if (build(inst, 1) != WAC_OK)
        return WAC_ERROR;
    publish(inst, wac_start_time(inst));
    return WAC_OK;
}

static WacStatus initial_outputs(WacInstance *inst)
{
    if (build(inst, 0) != WAC_OK)
        return WAC_WARNING;
    publish(inst, wac_start_time(inst));
    return WAC_OK;
}

static WacStatus do_step(WacInstance *inst, double t, double h)
{
    publish(inst, t + h);
    return WAC_OK;
}

const WacModel wac_model = {
    .model_identifier = "WAcrobotReference",
    .guid = WAC_GUID,
    .variables = wac_variables,
    .n_variables = WAC_N_VARIABLES,
    .data_size = sizeof(ReferenceData),
    .has_cs = 1,
    .has_me = 0,
    .n_states = 0,
    .n_event_indicators = 0,
    .initialize = initialize,
    .initial_outputs = initial_outputs,
    .do_step = do_step,
};
