/* WAcrobotReference as a native model (model_api.h), Co-Simulation only.
 *
 * The two LSPB trajectories of controller/trajectory.py (same formulas, same operation order,
 * same validation messages) with the timing of fmu_src/slaves/wacrobot_reference_fmu.py: the
 * outputs hold r(t_start) from initialisation mode on and r(t + h) after doStep(t, h).
 * Mode 2 (dynamic) also plays the plan table resources/plan.csv (header
 * time,theta1_plan,...,tau2_ff; linear interpolation, end rows held), mode 3 (swing-up) the
 * same with the gain columns K1_theta1,...,K2_omega3 after them; otherwise the plan outputs are
 * 0. The table is a cache (not part of the FMU state): it is read again from the
 * resources folder when a state is restored into a fresh instance.
 */
#include <errno.h>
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

/* Plan outputs: the planned state and feed-forward torques (8), and in the swing-up mode the
 * time-varying gain (12 more), in table column order. */
#define N_PLAN_STATE 8
#define N_PLAN 20
#define PLAN_FILE "plan.csv"
static const unsigned PLAN_VR[N_PLAN] = {
    VR_theta1_plan, VR_theta2_plan, VR_theta3_plan, VR_omega1_plan, VR_omega2_plan,
    VR_omega3_plan, VR_tau1_ff, VR_tau2_ff, VR_K1_theta1, VR_K1_theta2, VR_K1_theta3,
    VR_K1_omega1, VR_K1_omega2, VR_K1_omega3, VR_K2_theta1, VR_K2_theta2, VR_K2_theta3,
    VR_K2_omega1, VR_K2_omega2, VR_K2_omega3};

typedef struct {
    Lspb profile[2];   /* wheel, arm */
    int mode;          /* the mode the cache was built for */
} ReferenceData;

/* The plan table (cache): n rows of time + width values (8, or 20 in the swing-up mode). */
typedef struct {
    size_t n;
    size_t cursor;
    int width;
    double *rows;      /* n * (1 + width) */
} Plan;

static void free_plan(WacInstance *inst)
{
    Plan *plan = *wac_cache(inst);
    if (plan) {
        free(plan->rows);
        free(plan);
    }
    *wac_cache(inst) = NULL;
}

/* fmu_src.slaves.wacrobot_reference_fmu.read_plan_table; returns NULL and a message. */
static Plan *read_plan(const char *path, int mode, char *msg, size_t n_msg)
{
    const int width = mode == WAC_MODE_SWING_UP ? N_PLAN : N_PLAN_STATE;
    const char *header = width == N_PLAN
        ? "time,theta1_plan,theta2_plan,theta3_plan,omega1_plan,omega2_plan,omega3_plan,"
          "tau1_ff,tau2_ff,K1_theta1,K1_theta2,K1_theta3,K1_omega1,K1_omega2,K1_omega3,"
          "K2_theta1,K2_theta2,K2_theta3,K2_omega1,K2_omega2,K2_omega3"
        : "time,theta1_plan,theta2_plan,theta3_plan,omega1_plan,omega2_plan,omega3_plan,"
          "tau1_ff,tau2_ff";
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(msg, n_msg, "mode = %d needs the plan table %s in the FMU's resources folder "
                 "(%s): %s; wacrobot export-ssp writes it", mode, PLAN_FILE, path,
                 strerror(errno));
        return NULL;
    }
    Plan *plan = calloc(1, sizeof *plan);
    if (plan) plan->width = width;
    size_t capacity = 0, line_no = 0;
    char line[4096];
    int have_header = 0, ok = plan != NULL;
    while (ok && fgets(line, sizeof line, f)) {
        line_no++;
        size_t len = strlen(line);
        while (len && (line[len - 1] == '\n' || line[len - 1] == '\r' || line[len - 1] == ' '))
            line[--len] = '\0';
        if (!len)
            continue;
        if (!have_header) {
            char cleaned[4096];
            size_t j = 0;
            for (size_t i = 0; line[i] && j + 1 < sizeof cleaned; i++)
                if (line[i] != '"' && line[i] != ' ')
                    cleaned[j++] = line[i];
            cleaned[j] = '\0';
            if (strcmp(cleaned, header) != 0) {
                snprintf(msg, n_msg, "plan table %s: header must be %s", path, header);
                ok = 0;
            }
            have_header = 1;
            continue;
        }
        if (plan->n == capacity) {
            capacity = capacity ? 2 * capacity : 1024;
            double *grown = realloc(plan->rows, capacity * (1 + width) * sizeof(double));
            if (!grown) {
                snprintf(msg, n_msg, "plan table %s: out of memory", path);
                ok = 0;
                break;
            }
            plan->rows = grown;
        }
        double *row = plan->rows + plan->n * (1 + width);
        char *p = line, *end;
        int count = 0;
        while (count <= width) {
            row[count] = strtod(p, &end);
            if (end == p || !isfinite(row[count]))
                break;
            count++;
            p = end;
            while (*p == ' ')
                p++;
            if (*p == ',')
                p++;
            else
                break;
        }
        if (count != 1 + width || *p != '\0') {
            snprintf(msg, n_msg, "plan table %s line %lu: needs %d finite numbers", path,
                     (unsigned long)line_no, 1 + width);
            ok = 0;
        } else if (plan->n && !(row[0] > row[-(1 + width)])) {
            snprintf(msg, n_msg, "plan table %s line %lu: times must increase", path,
                     (unsigned long)line_no);
            ok = 0;
        } else {
            plan->n++;
        }
    }
    fclose(f);
    if (ok && plan->n == 0) {
        snprintf(msg, n_msg, "plan table %s is empty", path);
        ok = 0;
    }
    if (!ok && plan) {
        free(plan->rows);
        free(plan);
        plan = NULL;
    }
    return plan;
}

/* WAcrobotReference._plan_row: the plan outputs at t. */
static void plan_row(Plan *plan, double t, double out[N_PLAN])
{
    const int n_out = plan->width;
    const size_t w = 1 + (size_t)n_out;
    const double *rows = plan->rows;
    if (t <= rows[0]) {
        memcpy(out, rows + 1, n_out * sizeof(double));
        return;
    }
    if (t >= rows[(plan->n - 1) * w]) {
        memcpy(out, rows + (plan->n - 1) * w + 1, n_out * sizeof(double));
        return;
    }
    size_t k = plan->cursor < plan->n && rows[plan->cursor * w] <= t ? plan->cursor : 0;
    while (rows[(k + 1) * w] <= t)
        k++;
    plan->cursor = k;
    const double *a = rows + k * w, *b = rows + (k + 1) * w;
    if (a[0] == t) {
        memcpy(out, a + 1, n_out * sizeof(double));
        return;
    }
    const double f = (t - a[0]) / (b[0] - a[0]);
    for (int i = 0; i < n_out; i++)
        out[i] = a[1 + i] + f * (b[1 + i] - a[1 + i]);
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
                wac_log(inst, WAC_ERROR, "invalid parameters: %s trajectory (%s_start, "
                        "%s_end, %s_t0, %s_duration, %s_blend): %s",
                        TRAJ[k].prefix, TRAJ[k].prefix, TRAJ[k].prefix, TRAJ[k].prefix,
                        TRAJ[k].prefix, TRAJ[k].prefix, msg);
            return WAC_ERROR;
        }
    }
    const int mode = wac_int(inst)[VR_mode];
    if (!WAC_MODE_VALID(mode)) {
        if (report)
            wac_log(inst, WAC_ERROR, "invalid parameters: mode = %d is invalid: use "
                    WAC_MODE_CHOICES, mode);
        return WAC_ERROR;
    }
    d->mode = mode;
    free_plan(inst);
    if (WAC_MODE_PLAYS_PLAN(mode)) {
        char path[4096], msg[4600];
        if (!wac_resource_dir(inst)[0]) {
            /* Without a resources folder the path below would be "/plan.csv", a file of
             * the host's root folder. */
            if (report)
                wac_log(inst, WAC_ERROR, "invalid parameters: mode = %d needs the plan table "
                        "%s of the FMU's resources folder, but the host gave no resource "
                        "location at instantiation", mode, PLAN_FILE);
            return WAC_ERROR;
        }
        snprintf(path, sizeof path, "%s/%s", wac_resource_dir(inst), PLAN_FILE);
        Plan *plan = read_plan(path, mode, msg, sizeof msg);
        if (!plan) {
            if (report)
                wac_log(inst, WAC_ERROR, "invalid parameters: %s", msg);
            return WAC_ERROR;
        }
        *wac_cache(inst) = plan;
    }
    return WAC_OK;
}

static void publish(WacInstance *inst, double t)
{
    ReferenceData *d = wac_data(inst);
    double *r = wac_real(inst);
    double plan[N_PLAN] = {0};
    for (int k = 0; k < 2; k++)
        lspb_eval(&d->profile[k], t, &r[TRAJ[k].pos], &r[TRAJ[k].vel]);
    if (*wac_cache(inst))
        plan_row(*wac_cache(inst), t, plan);
    for (int i = 0; i < N_PLAN; i++)
        r[PLAN_VR[i]] = plan[i];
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

/* A restored state carries the parameters; the plan table is re-read if the mode needs it. */
static WacStatus restored(WacInstance *inst)
{
    if (!wac_is_initialized(inst))
        return WAC_OK;
    return build(inst, 1);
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
    .free_cache = free_plan,
};
