/* WAcrobotReference as a native model (model_api.h), Co-Simulation only.
 *
 * The two LSPB trajectories of controller/trajectory.py (same formulas, same operation order,
 * same validation messages) with the timing of fmu_src/slaves/wacrobot_reference_fmu.py: the
 * outputs hold r(t_start) from initialisation mode on and r(t + h) after doStep(t, h).
 *
 * mode = 2 (dynamic): also plays the plan table resources/plan.csv that wacrobot writes (header
 * "time,theta1_plan,...,tau2_ff", one row per communication point), interpolated linearly
 * between rows and held before the first / after the last, as the pythonfmu flavour does. The
 * table lives in the unsaved cache (it is reloaded after an FMU state is restored).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define WAC_VARIABLE_TABLE
#include "WAcrobotReference_variables.h"
#include "wacrobot_guid.h"

typedef struct {
    double start, end, t0, duration, blend, velocity, acceleration;
} Lspb;

typedef struct {
    Lspb profile[2];   /* wheel, arm */
    long cursor;       /* plan row of the last lookup (a search hint) */
} ReferenceData;

#define PLAN_FILE "plan.csv"
#define PLAN_COLS 8
static const unsigned PLAN_VR[PLAN_COLS] = {
    VR_theta1_plan, VR_theta2_plan, VR_theta3_plan, VR_omega1_plan, VR_omega2_plan,
    VR_omega3_plan, VR_tau1_ff, VR_tau2_ff};
static const char PLAN_HEADER[] = "time,theta1_plan,theta2_plan,theta3_plan,omega1_plan,"
                                  "omega2_plan,omega3_plan,tau1_ff,tau2_ff";

typedef struct {
    long n;
    double *t;      /* n times */
    double *row;    /* n x PLAN_COLS values */
} PlanTable;

static void plan_free(PlanTable *plan)
{
    if (plan) {
        free(plan->t);
        free(plan->row);
        free(plan);
    }
}

static void free_cache(WacInstance *inst)
{
    plan_free(*wac_cache(inst));
    *wac_cache(inst) = NULL;
}

/* Reads resources/plan.csv; NULL with the reason in msg. */
static PlanTable *plan_read(WacInstance *inst, char *msg, size_t n)
{
    const char *dir = wac_resource_dir(inst);
    char path[4096], line[4096];
    if (!dir) {
        snprintf(msg, n, "mode = 2 needs the plan table " PLAN_FILE " in the FMU's resources "
                 "folder, but the importer gave no file:// resource location");
        return NULL;
    }
    snprintf(path, sizeof path, "%s%s" PLAN_FILE, dir,
             dir[0] && dir[strlen(dir) - 1] == '/' ? "" : "/");
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(msg, n, "mode = 2 needs the plan table " PLAN_FILE " in the FMU's resources "
                 "folder (%s); wacrobot export-ssp writes it", path);
        return NULL;
    }
    PlanTable *plan = calloc(1, sizeof *plan);
    long cap = 0, number = 1;
    int ok = plan != NULL;
    if (ok && (!fgets(line, sizeof line, f) || (line[strcspn(line, "\r\n")] = '\0',
                                                strcmp(line, PLAN_HEADER) != 0))) {
        snprintf(msg, n, "plan table %s: header must be %s", path, PLAN_HEADER);
        ok = 0;
    }
    while (ok && fgets(line, sizeof line, f)) {
        number++;
        line[strcspn(line, "\r\n")] = '\0';
        if (!line[0])
            continue;
        if (plan->n == cap) {
            cap = cap ? 2 * cap : 1024;
            double *t = realloc(plan->t, cap * sizeof *t);
            if (t)
                plan->t = t;
            double *row = realloc(plan->row, cap * PLAN_COLS * sizeof *row);
            if (row)
                plan->row = row;
            if (!t || !row) {
                snprintf(msg, n, "plan table %s: out of memory", path);
                ok = 0;
                break;
            }
        }
        double v[PLAN_COLS + 1];
        char *p = line, *end;
        int k;
        for (k = 0; k <= PLAN_COLS; k++) {
            v[k] = strtod(p, &end);
            if (end == p || !isfinite(v[k]))
                break;
            p = end;
            if (k < PLAN_COLS) {
                if (*p != ',')
                    break;
                p++;
            }
        }
        if (k <= PLAN_COLS || *p) {
            snprintf(msg, n, "plan table %s line %ld: needs %d finite numbers", path, number,
                     PLAN_COLS + 1);
            ok = 0;
        } else if (plan->n && !(v[0] > plan->t[plan->n - 1])) {
            snprintf(msg, n, "plan table %s line %ld: times must increase", path, number);
            ok = 0;
        } else {
            plan->t[plan->n] = v[0];
            memcpy(plan->row + plan->n * PLAN_COLS, v + 1, PLAN_COLS * sizeof(double));
            plan->n++;
        }
    }
    fclose(f);
    if (ok && plan->n == 0) {
        snprintf(msg, n, "plan table %s is empty", path);
        ok = 0;
    }
    if (!ok) {
        if (!plan)
            snprintf(msg, n, "plan table %s: out of memory", path);
        plan_free(plan);
        return NULL;
    }
    return plan;
}

/* The plan at t into out[PLAN_COLS] (fmu_src/slaves/wacrobot_reference_fmu.py _plan_row). */
static void plan_eval(const PlanTable *plan, long *cursor, double t, double out[PLAN_COLS])
{
    const double *row;
    if (t <= plan->t[0]) {
        row = plan->row;
    } else if (t >= plan->t[plan->n - 1]) {
        row = plan->row + (plan->n - 1) * PLAN_COLS;
    } else {
        long k = (*cursor >= 0 && *cursor < plan->n && plan->t[*cursor] <= t) ? *cursor : 0;
        while (plan->t[k + 1] <= t)
            k++;
        *cursor = k;
        row = plan->row + k * PLAN_COLS;
        if (plan->t[k] != t) {
            const double f = (t - plan->t[k]) / (plan->t[k + 1] - plan->t[k]);
            const double *next = row + PLAN_COLS;
            for (int j = 0; j < PLAN_COLS; j++)
                out[j] = row[j] + f * (next[j] - row[j]);
            return;
        }
    }
    memcpy(out, row, PLAN_COLS * sizeof(double));
}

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
    const int mode = wac_int(inst)[VR_mode];
    if (mode != 1 && mode != 2) {
        if (report)
            wac_log(inst, WAC_ERROR, "%s: invalid parameters: mode = %d is invalid: use 1 "
                    "(quasi-static) or 2 (dynamic)", wac_instance_name(inst), mode);
        return WAC_ERROR;
    }
    if (mode == 1) {
        free_cache(inst);
    } else if (!*wac_cache(inst)) {
        char msg[4400];
        PlanTable *plan = plan_read(inst, msg, sizeof msg);
        if (!plan) {
            if (report)
                wac_log(inst, WAC_ERROR, "%s: invalid parameters: %s", wac_instance_name(inst),
                        msg);
            return WAC_ERROR;
        }
        *wac_cache(inst) = plan;
        d->cursor = 0;
    }
    return WAC_OK;
}

static void publish(WacInstance *inst, double t)
{
    ReferenceData *d = wac_data(inst);
    double *r = wac_real(inst);
    for (int k = 0; k < 2; k++)
        lspb_eval(&d->profile[k], t, &r[TRAJ[k].pos], &r[TRAJ[k].vel]);
    const PlanTable *plan = *wac_cache(inst);
    if (plan && wac_int(inst)[VR_mode] == 2) {
        double v[PLAN_COLS];
        plan_eval(plan, &d->cursor, t, v);
        for (int j = 0; j < PLAN_COLS; j++)
            r[PLAN_VR[j]] = v[j];
    }
}

static WacStatus restored(WacInstance *inst)
{
    /* The table is not part of the saved state: reload it for the restored parameters. */
    free_cache(inst);
    return wac_is_initialized(inst) ? build(inst, 1) : WAC_OK;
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
    .restored = restored,
    .free_cache = free_cache,
};
