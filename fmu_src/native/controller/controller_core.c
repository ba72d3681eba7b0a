/* FMI-agnostic core of the native WAcrobotController (see controller_core.h).
 *
 * Validation follows the pythonfmu controller in the same order (the design model as
 * plant.WAcrobotParameters, the torque limits, tracked_arm, Q, R, then the schedule as
 * controller.GainSchedule), so the first complaint is about the same parameter.
 *
 * The manifold comes from the generated equations (plant/equilibrium.py printed by
 * scenarios/packaging/codegen.py): C and the gravity moments from wac_manifold_moments (bit for
 * bit plant.parameter_C), the feasible ranges from wac_first/second_arm_limit, and the design
 * points from wac_equilibrium_first/second_arm, as controller/schedule.py takes them from plant.
 * The per-step reference evaluates the same closed forms inline with those constants, in the
 * order of controller/reference.py's scalar path, so both controllers agree to rounding. Every
 * grid point is also checked to be an equilibrium of the generated model (G2(q_eq) = 0 and
 * tau2_eq = G3(q_eq) to rounding), so a manifold inconsistent with the dynamics fails loudly.
 */
#include "controller_core.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "care.h"
#include "wacrobot_controller_parameters.h"
#include "wacrobot_equations.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* plant.PARAMETERS (names, Table 2 defaults) and controller.CONTROLLER_PARAMETERS (weights,
 * schedule ranges), generated into wacrobot_equations.h and WAcrobotController_variables.h. */
static const char *const PARAMETER_NAMES[WAC_CTRL_NPARAM] = WAC_PARAMETER_NAMES_INIT;
static const double TABLE2[WAC_CTRL_NPARAM] = WAC_PARAMETER_DEFAULTS_INIT;
static const double DEFAULT_Q[6] = WAC_CTRL_DEFAULT_Q_INIT;
static const double DEFAULT_R[2] = WAC_CTRL_DEFAULT_R_INIT;
/* per tracked arm (index 1, 2) */
static const double DEFAULT_RANGE[3][2] = WAC_CTRL_DEFAULT_RANGE_INIT;
static const char *const TRACKED_NAME[3] = {"", "theta2", "theta3_abs"};

const char *wac_ctrl_parameter_name(int i)
{
    return (i >= 0 && i < WAC_CTRL_NPARAM) ? PARAMETER_NAMES[i] : "?";
}

static void say(char *msg, size_t size, const char *fmt, ...)
{
    if (!msg || size == 0) return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, size, fmt, ap);
    va_end(ap);
}

void wac_ctrl_default_params(wac_ctrl_params *p)
{
    memset(p, 0, sizeof *p);
    memcpy(p->design, TABLE2, sizeof TABLE2);
    p->wheel_reaction = 0;
    p->tracked_arm = 1;
    memcpy(p->Q, DEFAULT_Q, sizeof DEFAULT_Q);
    memcpy(p->R, DEFAULT_R, sizeof DEFAULT_R);
    p->schedule_min = p->schedule_max = 0.0;
    p->schedule_points = WAC_CTRL_DEFAULT_POINTS;
    p->tau1_max = p->tau2_max = WAC_CTRL_NO_LIMIT;
}

int wac_ctrl_same_params(const wac_ctrl_params *a, const wac_ctrl_params *b)
{
    for (int i = 0; i < WAC_CTRL_NPARAM; ++i) if (a->design[i] != b->design[i]) return 0;
    for (int i = 0; i < 6; ++i) if (a->Q[i] != b->Q[i]) return 0;
    return (!a->wheel_reaction) == (!b->wheel_reaction) && a->tracked_arm == b->tracked_arm
           && a->R[0] == b->R[0] && a->R[1] == b->R[1]
           && a->schedule_min == b->schedule_min && a->schedule_max == b->schedule_max
           && a->schedule_points == b->schedule_points
           && a->tau1_max == b->tau1_max && a->tau2_max == b->tau2_max;
}

wac_ctrl *wac_ctrl_create(void)
{
    return calloc(1, sizeof(wac_ctrl));
}

void wac_ctrl_destroy(wac_ctrl *ctrl)
{
    if (!ctrl) return;
    wac_ctrl_release(ctrl);
    free(ctrl);
}

int wac_ctrl_table(const wac_ctrl *ctrl, const double **grid, const double **gains)
{
    if (!ctrl->ready) return 0;
    if (grid) *grid = ctrl->grid;
    if (gains) *gains = ctrl->gains;
    return ctrl->points;
}

void wac_ctrl_release(wac_ctrl *ctrl)
{
    free(ctrl->grid);
    free(ctrl->gains);
    free(ctrl->base);
    free(ctrl->delta);
    ctrl->grid = ctrl->gains = ctrl->base = ctrl->delta = NULL;
    ctrl->ready = 0;
}

/* ---- validation (messages as the pythonfmu controller's) ----------------------------------- */

/* The design model's parameters: the generated plant.ParameterSpec checks. */
static wac_ctrl_status check_design_model(const double *d, char *msg, size_t size)
{
    return wac_check_parameters(d, msg, size) == 0 ? WAC_CTRL_OK : WAC_CTRL_INVALID_PARAMETER;
}

static wac_ctrl_status torque_limit(const char *name, double value, double *limit,
                                    char *msg, size_t size)
{
    if (value >= WAC_CTRL_NO_LIMIT) value = INFINITY;
    if (!(value > 0.0)) {   /* also refuses nan */
        say(msg, size, "%s = %.15g N.m must be positive (%g or more = no limit)", name, value,
            WAC_CTRL_NO_LIMIT);
        return WAC_CTRL_INVALID_PARAMETER;
    }
    *limit = value;
    return WAC_CTRL_OK;
}

static wac_ctrl_status check_weights(const wac_ctrl_params *p, char *msg, size_t size)
{
    for (int i = 0; i < 6; ++i) {
        if (!isfinite(p->Q[i])) {
            say(msg, size, "Q%d = %g must be finite", i + 1, p->Q[i]);
            return WAC_CTRL_INVALID_PARAMETER;
        }
        if (p->Q[i] < 0.0) {
            say(msg, size, "Q%d = %g must be non-negative (Q must be positive semi-definite)",
                i + 1, p->Q[i]);
            return WAC_CTRL_INVALID_PARAMETER;
        }
    }
    for (int i = 0; i < 2; ++i) {
        if (!isfinite(p->R[i])) {
            say(msg, size, "R%d = %g must be finite", i + 1, p->R[i]);
            return WAC_CTRL_INVALID_PARAMETER;
        }
        if (!(p->R[i] > 0.0)) {
            say(msg, size, "R%d = %g must be positive (R must be positive definite)",
                i + 1, p->R[i]);
            return WAC_CTRL_INVALID_PARAMETER;
        }
    }
    return WAC_CTRL_OK;
}

/* ---- manifold ------------------------------------------------------------------------------ */

static void manifold_constants(wac_ctrl *c, const double *design)
{
    double first, second;
    wac_manifold_moments(design, &first, &second);   /* m3 l2 + m2 lc2, m3 lc3 */
    c->c = first / second;                           /* == wac_parameter_C, eq. 15 */
    c->first_moment_g = first * design[WAC_P_g];
    c->second_moment_g = second * design[WAC_P_g];
    c->inv_l1 = 1.0 / design[WAC_P_l1];
    c->limit = c->tracked_arm == 1 ? wac_first_arm_limit(design) : wac_second_arm_limit(design);
}

static void infeasible(const wac_ctrl *c, double value, char *msg, size_t size)
{
    const char *name = TRACKED_NAME[c->tracked_arm];
    /* plant.equilibrium.infeasible's rule: six digits, or every digit when six would print
     * the value as its limit (one ulp outside the range). */
    char shown_value[32], shown_limit[32];
    snprintf(shown_value, sizeof shown_value, "%.6g", fabs(value));
    snprintf(shown_limit, sizeof shown_limit, "%.6g", c->limit);
    int digits = strcmp(shown_value, shown_limit) != 0 ? 6 : 17;
    say(msg, size, "no equilibrium for %s = %.*g rad: with C = %.6g the feasible range is "
        "|%s| <= %.*g rad (%.4g deg)", name, digits, value, c->c, name, digits, c->limit,
        c->limit * 180.0 / M_PI);
}

/* The manifold point and rates for the tracked angle sigma and its rate (reference.py's scalar
 * path, the same operations in the same order). */
static wac_ctrl_status manifold_point(const wac_ctrl *ctrl, double sigma, double rate,
                                      double *theta2, double *theta3_abs, double *omega2,
                                      double *omega3_abs, double *tau2, char *msg, size_t size)
{
    double c = ctrl->c;
    if (!(-ctrl->limit <= sigma && sigma <= ctrl->limit)) {   /* also refuses nan */
        infeasible(ctrl, sigma, msg, size);
        return WAC_CTRL_INFEASIBLE_REFERENCE;
    }
    if (ctrl->tracked_arm == 1) {
        double s2 = sin(sigma);
        double ratio = -c * s2;
        ratio = ratio < -1.0 ? -1.0 : (ratio > 1.0 ? 1.0 : ratio);
        double root = 1.0 - ratio * ratio;
        *theta2 = sigma;
        *omega2 = rate;
        *theta3_abs = asin(ratio);
        /* d theta3_abs / d theta2 = -C cos theta2 / sqrt(1 - C^2 sin^2 theta2) */
        *omega3_abs = -c * cos(sigma) / sqrt(root > 1e-300 ? root : 1e-300) * rate;
        *tau2 = ctrl->first_moment_g * s2;
    } else {
        double s3 = sin(sigma);
        double ratio = -s3 / c;
        ratio = ratio < -1.0 ? -1.0 : (ratio > 1.0 ? 1.0 : ratio);
        double root = 1.0 - ratio * ratio;
        *theta3_abs = sigma;
        *omega3_abs = rate;
        *theta2 = asin(ratio);
        if (root > 0.0) {
            *omega2 = -cos(sigma) / c / sqrt(root) * rate;
        } else if (rate == 0.0) {
            *omega2 = 0.0;
        } else {
            say(msg, size, "theta3_abs = %.6g rad is at the edge of the feasible range "
                "|theta3_abs| <= %.6g rad, where the first arm's rate would be unbounded: "
                "arm_rate_ref must be 0 there", sigma, ctrl->limit);
            return WAC_CTRL_INFEASIBLE_REFERENCE;
        }
        *tau2 = -ctrl->second_moment_g * s3;
    }
    return WAC_CTRL_OK;
}

/* ---- design -------------------------------------------------------------------------------- */

static wac_ctrl_status design_point(const wac_ctrl *c, const wac_ctrl_params *p, double sigma,
                                    int index, double K[12], wac_care_info *info,
                                    char *msg, size_t size)
{
    const char *name = TRACKED_NAME[c->tracked_arm];
    double eq[5];   /* theta2, theta3 (relative), theta3_abs, tau1, tau2 */
    int found = c->tracked_arm == 1 ? wac_equilibrium_first_arm(p->design, sigma, eq)
                                    : wac_equilibrium_second_arm(p->design, sigma, eq);
    if (found != 0) {
        say(msg, size, "LQR design failed at %s = %.6g rad (grid point %d of %d): no "
            "equilibrium there", name, sigma, index + 1, c->points);
        return WAC_CTRL_DESIGN_FAILED;
    }
    double tau2 = eq[4];
    /* The manifold point must be an equilibrium of the generated model (see file comment). */
    double q[3] = {0.0, eq[0], eq[1]}, G[3];
    wac_gravity(p->design, q, G);
    double scale = fabs(c->first_moment_g) + fabs(c->second_moment_g);
    if (fabs(G[1]) > 1e-12 * scale || fabs(G[2] - tau2) > 1e-12 * scale) {
        say(msg, size, "LQR design failed at %s = %.6g rad (grid point %d of %d): the manifold "
            "point is not an equilibrium of the generated model (G2 = %.3g N.m, G3 - tau2_eq = "
            "%.3g N.m)", name, sigma, index + 1, c->points, G[1], G[2] - tau2);
        return WAC_CTRL_DESIGN_FAILED;
    }
    double x[6] = {0.0, eq[0], eq[1], 0.0, 0.0, 0.0}, u[2] = {0.0, tau2};
    double A[36], B[12], Q[36] = {0}, P[36];
    wac_jacobians(p->design, p->wheel_reaction != 0, x, u, A, B);
    for (int i = 0; i < 6; ++i) Q[i * 6 + i] = p->Q[i];
    for (int i = 0; i < 36; ++i)
        if (!isfinite(A[i]) || (i < 12 && !isfinite(B[i]))) {
            say(msg, size, "LQR design failed at %s = %.6g rad (grid point %d of %d): the "
                "linearisation is not finite", name, sigma, index + 1, c->points);
            return WAC_CTRL_DESIGN_FAILED;
        }
    wac_care_status st = wac_care_solve(A, B, Q, p->R, P, K, info);
    if (st != WAC_CARE_OK) {
        say(msg, size, "LQR design failed at %s = %.6g rad (grid point %d of %d): %s", name,
            sigma, index + 1, c->points, wac_care_status_text(st));
        return WAC_CTRL_DESIGN_FAILED;
    }
    return WAC_CTRL_OK;
}

wac_ctrl_status wac_ctrl_design(wac_ctrl *ctrl, const wac_ctrl_params *params,
                                char *msg, size_t size)
{
    wac_ctrl c;
    wac_ctrl_status st;
    memset(&c, 0, sizeof c);
    c.params = *params;
    const wac_ctrl_params *p = &c.params;

    if ((st = check_design_model(p->design, msg, size)) != WAC_CTRL_OK) return st;
    if ((st = torque_limit("tau1_max", p->tau1_max, &c.tau1_max, msg, size)) != WAC_CTRL_OK)
        return st;
    if ((st = torque_limit("tau2_max", p->tau2_max, &c.tau2_max, msg, size)) != WAC_CTRL_OK)
        return st;
    c.saturate = isfinite(c.tau1_max) || isfinite(c.tau2_max);
    if (p->tracked_arm != 1 && p->tracked_arm != 2) {
        say(msg, size, "tracked_arm = %d is invalid: use 1 (first-arm angle theta2) or 2 "
            "(absolute second-arm angle theta3_abs)", p->tracked_arm);
        return WAC_CTRL_INVALID_PARAMETER;
    }
    c.tracked_arm = p->tracked_arm;
    if ((st = check_weights(p, msg, size)) != WAC_CTRL_OK) return st;

    /* Schedule range: 0 and 0 with more than one point selects the tracked arm's default. */
    int n = p->schedule_points;
    double lo = p->schedule_min, hi = p->schedule_max;
    if (lo == 0.0 && hi == 0.0 && n > 1) {
        lo = DEFAULT_RANGE[c.tracked_arm][0];
        hi = DEFAULT_RANGE[c.tracked_arm][1];
    }
    if (n < 1 || n > WAC_CTRL_MAX_POINTS) {
        say(msg, size, "schedule_points = %d must be an integer in 1..%d", n,
            WAC_CTRL_MAX_POINTS);
        return WAC_CTRL_INVALID_PARAMETER;
    }
    if (!isfinite(lo) || !isfinite(hi)) {
        say(msg, size, "%s = %g must be finite", isfinite(lo) ? "schedule_max" : "schedule_min",
            isfinite(lo) ? hi : lo);
        return WAC_CTRL_INVALID_PARAMETER;
    }
    manifold_constants(&c, p->design);
    if (!(-c.limit <= lo && lo <= hi && hi <= c.limit)) {
        say(msg, size, "schedule range [%g, %g] rad must satisfy -%.6g <= schedule_min <= "
            "schedule_max <= %.6g rad: the feasible range of %s on the manifold (C = %.6g)",
            lo, hi, c.limit, c.limit, TRACKED_NAME[c.tracked_arm], c.c);
        return WAC_CTRL_INVALID_PARAMETER;
    }
    if (n == 1 && lo != hi) {
        say(msg, size, "schedule_points = 1 (a fixed gain) needs schedule_min == schedule_max");
        return WAC_CTRL_INVALID_PARAMETER;
    }
    if (n > 1 && !(lo < hi)) {
        say(msg, size, "schedule_points = %d needs schedule_min < schedule_max, got [%g, %g]",
            n, lo, hi);
        return WAC_CTRL_INVALID_PARAMETER;
    }
    c.schedule_min = lo;
    c.schedule_max = hi;
    c.points = n;
    c.intervals = n > 1 ? n - 1 : 1;
    c.inv_spacing = n > 1 ? (double)(n - 1) / (hi - lo) : 0.0;

    c.grid = malloc(sizeof(double) * (size_t)n);
    c.gains = malloc(sizeof(double) * 12 * (size_t)n);
    c.base = malloc(sizeof(double) * 12 * (size_t)c.intervals);
    c.delta = malloc(sizeof(double) * 12 * (size_t)c.intervals);
    if (!c.grid || !c.gains || !c.base || !c.delta) {
        wac_ctrl_release(&c);
        say(msg, size, "out of memory for a gain table of %d points", n);
        return WAC_CTRL_NO_MEMORY;
    }
    /* numpy.linspace: lo + j * step, the last point exactly hi */
    double step = n > 1 ? (hi - lo) / (double)(n - 1) : 0.0;
    for (int j = 0; j < n; ++j) c.grid[j] = (double)j * step + lo;
    if (n > 1) c.grid[n - 1] = hi;

    for (int j = 0; j < n; ++j) {
        wac_care_info info;
        st = design_point(&c, p, c.grid[j], j, c.gains + 12 * j, &info, msg, size);
        if (st != WAC_CTRL_OK) { wac_ctrl_release(&c); return st; }
        if (info.sign_iterations > c.max_sign_iterations) c.max_sign_iterations = info.sign_iterations;
        if (info.newton_steps > c.max_newton_steps) c.max_newton_steps = info.newton_steps;
        if (info.residual > c.max_residual) c.max_residual = info.residual;
    }
    /* Per interval the gain at its left end and the difference to its right end. */
    if (n == 1) {
        memcpy(c.base, c.gains, sizeof(double) * 12);
        memset(c.delta, 0, sizeof(double) * 12);
    } else {
        for (int i = 0; i < c.intervals; ++i)
            for (int k = 0; k < 12; ++k) {
                c.base[12 * i + k] = c.gains[12 * i + k];
                c.delta[12 * i + k] = c.gains[12 * (i + 1) + k] - c.gains[12 * i + k];
            }
    }
    c.ready = 1;
    wac_ctrl_release(ctrl);
    *ctrl = c;
    if (msg && size) msg[0] = '\0';
    return WAC_CTRL_OK;
}

/* ---- law ----------------------------------------------------------------------------------- */

/* Python's min(a, b) and max(a, b): the first argument unless the second compares smaller
 * (larger), so a nan second argument gives the first. */
static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }

/* The shortest %g form of v that reads back exactly (like Python's repr), in buf[32]. */
static const char *shortest(double v, char buf[32])
{
    for (int digits = 15; digits <= 17; ++digits) {
        snprintf(buf, 32, "%.*g", digits, v);
        if (strtod(buf, NULL) == v) break;
    }
    return buf;
}

/* snprintf at msg + used; returns the characters added (0 once the buffer is full). */
static size_t append(char *msg, size_t size, size_t used, const char *fmt, ...)
{
    if (!msg || used + 1 >= size) return 0;
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(msg + used, size - used, fmt, ap);
    va_end(ap);
    if (n < 0) return 0;
    return (size_t)n < size - used ? (size_t)n : size - used - 1;
}

/* (interval index, fraction in [0, 1]) of sigma on the grid, clamped (schedule.py locate). */
static void locate(const wac_ctrl *c, double sigma, int *index, double *fraction)
{
    double pos = (sigma - c->schedule_min) * c->inv_spacing;
    if (pos <= 0.0) { *index = 0; *fraction = 0.0; return; }
    if (pos >= c->intervals) {
        *index = c->intervals - 1;
        *fraction = c->inv_spacing != 0.0 ? 1.0 : 0.0;
        return;
    }
    int i = (int)pos;
    *index = i;
    *fraction = pos - i;
}

void wac_ctrl_gain(const wac_ctrl *c, double sigma, double K[12])
{
    int i;
    double f;
    locate(c, sigma, &i, &f);
    for (int k = 0; k < 12; ++k) K[k] = c->base[12 * i + k] + f * c->delta[12 * i + k];
}

wac_ctrl_status wac_ctrl_reference(const wac_ctrl *ctrl, double x_ref, double v_ref,
                                   double arm_ref, double arm_rate_ref, double state[6],
                                   double ref[3], char *msg, size_t size)
{
    double theta2, theta3_abs, omega2, omega3_abs, tau2;
    wac_ctrl_status st = manifold_point(ctrl, arm_ref, arm_rate_ref, &theta2, &theta3_abs,
                                        &omega2, &omega3_abs, &tau2, msg, size);
    if (st != WAC_CTRL_OK) return st;
    state[0] = x_ref * ctrl->inv_l1;
    state[1] = theta2;
    state[2] = theta3_abs - theta2;
    state[3] = v_ref * ctrl->inv_l1;
    state[4] = omega2;
    state[5] = omega3_abs - omega2;
    ref[0] = theta2;
    ref[1] = theta3_abs;
    ref[2] = tau2;
    return WAC_CTRL_OK;
}

/* K(sigma) e = K_i e + f (K_{i+1} - K_i) e, one sum per torque, in law.py's order. */
static void gain_product(const wac_ctrl *ctrl, double sigma, const double e[6], double ke[2])
{
    int i;
    double f;
    locate(ctrl, sigma, &i, &f);
    const double *a = ctrl->base + 12 * i, *d = ctrl->delta + 12 * i;
    for (int row = 0; row < 2; ++row, a += 6, d += 6) {
        double ka = a[0] * e[0] + a[1] * e[1] + a[2] * e[2] + a[3] * e[3] + a[4] * e[4]
                    + a[5] * e[5];
        double kd = d[0] * e[0] + d[1] * e[1] + d[2] * e[2] + d[3] * e[3] + d[4] * e[4]
                    + d[5] * e[5];
        ke[row] = ka + f * kd;
    }
}

/* Saturate (law.py: max(-m, min(m, tau)), Python's min/max on nan), refuse non-finite outputs
 * (finite but huge inputs overflow the gain product: the pythonfmu controller refuses them,
 * naming the outputs and the inputs), and write out[5]. */
static wac_ctrl_status finish(const wac_ctrl *ctrl, double tau1, double tau2,
                              const double ref[3], const char *const *input_names,
                              const double *inputs, int n_inputs, double out[5], char *msg,
                              size_t size)
{
    static const char *const OUT[5] = {"tau1", "tau2", "theta2_ref", "theta3_abs_ref",
                                       "tau2_eq"};
    if (ctrl->saturate) {
        tau1 = py_max(-ctrl->tau1_max, py_min(ctrl->tau1_max, tau1));
        tau2 = py_max(-ctrl->tau2_max, py_min(ctrl->tau2_max, tau2));
    }
    const double result[5] = {tau1, tau2, ref[0], ref[1], ref[2]};
    int finite = 1;
    for (int k = 0; k < 5; ++k) finite = finite && isfinite(result[k]);
    if (!finite) {
        size_t used = 0;
        int first = 1;
        if (msg && size) msg[0] = '\0';
        used += append(msg, size, used, "non-finite outputs ");
        for (int j = 0; j < 5; ++j)
            if (!isfinite(result[j])) {
                used += append(msg, size, used, "%s%s = %g", first ? "" : ", ", OUT[j],
                               result[j]);
                first = 0;
            }
        used += append(msg, size, used, " from the inputs ");
        for (int j = 0; j < n_inputs; ++j) {
            char value[32];
            used += append(msg, size, used, "%s%s = %s", j ? ", " : "", input_names[j],
                           shortest(inputs[j], value));
        }
        return WAC_CTRL_NONFINITE_OUTPUT;
    }
    memcpy(out, result, sizeof result);
    return WAC_CTRL_OK;
}

wac_ctrl_status wac_ctrl_output(const wac_ctrl *ctrl, const double x[6], const double refs[4],
                                double out[5], char *msg, size_t size)
{
    static const char *const IN[10] = {"theta1", "theta2", "theta3", "omega1", "omega2",
                                       "omega3", "x_ref", "v_ref", "arm_ref", "arm_rate_ref"};
    double r[6], ref[3], e[6], ke[2], inputs[10];
    wac_ctrl_status st = wac_ctrl_reference(ctrl, refs[0], refs[1], refs[2], refs[3], r, ref,
                                            msg, size);
    if (st != WAC_CTRL_OK) return st;
    for (int k = 0; k < 6; ++k) e[k] = x[k] - r[k];
    gain_product(ctrl, refs[2], e, ke);
    memcpy(inputs, x, 6 * sizeof(double));
    memcpy(inputs + 6, refs, 4 * sizeof(double));
    /* u = u_eq - K e with u_eq = (0, tau2_eq) */
    return finish(ctrl, -ke[0], ref[2] - ke[1], ref, IN, inputs, 10, out, msg, size);
}

double wac_wrap_angle(double x)
{
    /* Python's float %: fmod (exact), then the divisor's sign; the same two roundings. */
    const double two_pi = 2.0 * 3.141592653589793;
    double m = fmod(x + 3.141592653589793, two_pi);
    if (m != 0.0 && m < 0.0) m += two_pi;
    return m - 3.141592653589793;
}

static int catch_latch(int caught, const double x[6], double x_ref, double l1,
                       const double enter[3], const double leave[3])
{
    double angle = py_max(fabs(wac_wrap_angle(x[1])), fabs(wac_wrap_angle(x[2])));
    double rate = py_max(py_max(fabs(x[4]), fabs(x[5])), fabs(x[3]) * l1);
    double position = fabs(l1 * x[0] - x_ref);
    if (caught)
        return !(angle > leave[0] || rate > leave[1] || position > leave[2]);
    return angle < enter[0] && rate < enter[1] && position < enter[2];
}

wac_ctrl_status wac_ctrl_output_swingup(const wac_ctrl *ctrl, const double x[6],
                                        const double row[20], double x_ref,
                                        const double enter[3], const double leave[3],
                                        int *caught, double out[5], char *msg, size_t size)
{
    static const char *const IN[27] = {
        "theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "x_ref", "theta1_plan",
        "theta2_plan", "theta3_plan", "omega1_plan", "omega2_plan", "omega3_plan", "tau1_ff",
        "tau2_ff", "K1_theta1", "K1_theta2", "K1_theta3", "K1_omega1", "K1_omega2",
        "K1_omega3", "K2_theta1", "K2_theta2", "K2_theta3", "K2_omega1", "K2_omega2",
        "K2_omega3"};
    const double l1 = ctrl->params.design[3];
    int latch = catch_latch(*caught, x, x_ref, l1, enter, leave);
    wac_ctrl_status st;
    if (latch) {
        double e2 = wac_wrap_angle(x[1]), e3 = wac_wrap_angle(x[2]);
        const double xw[6] = {x[0], e2, e3, x[3], x[4], x[5]};
        const double refs[4] = {x_ref, 0.0, 0.0, 0.0};
        double res[5];
        st = wac_ctrl_output(ctrl, xw, refs, res, msg, size);
        if (st != WAC_CTRL_OK) return st;
        res[2] = x[1] - e2;
        res[3] = x[1] - e2 + x[2] - e3;
        memcpy(out, res, sizeof res);
    } else {
        double e[6], inputs[27];
        for (int k = 0; k < 6; ++k) e[k] = x[k] - row[k];
        const double *k1 = row + 8, *k2 = row + 14;
        double tau1 = row[6] - (k1[0] * e[0] + k1[1] * e[1] + k1[2] * e[2] + k1[3] * e[3]
                                + k1[4] * e[4] + k1[5] * e[5]);
        double tau2 = row[7] - (k2[0] * e[0] + k2[1] * e[1] + k2[2] * e[2] + k2[3] * e[3]
                                + k2[4] * e[4] + k2[5] * e[5]);
        memcpy(inputs, x, 6 * sizeof(double));
        inputs[6] = x_ref;
        memcpy(inputs + 7, row, 20 * sizeof(double));
        const double planned[3] = {row[1], row[1] + row[2], 0.0};
        st = finish(ctrl, tau1, tau2, planned, IN, inputs, 27, out, msg, size);
        if (st != WAC_CTRL_OK) return st;
    }
    *caught = latch;
    return WAC_CTRL_OK;
}

wac_ctrl_status wac_ctrl_output_dynamic(const wac_ctrl *ctrl, const double x[6],
                                        const double plan[6], const double u_ff[2],
                                        double arm_ref, double out[5], char *msg, size_t size)
{
    static const char *const IN[15] = {
        "theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "arm_ref", "theta1_plan",
        "theta2_plan", "theta3_plan", "omega1_plan", "omega2_plan", "omega3_plan", "tau1_ff",
        "tau2_ff"};
    double r[6], ref[3], e[6], ke[2], inputs[15];
    /* the manifold's holding torque at arm_ref (and its feasibility: the gains live there) */
    wac_ctrl_status st = wac_ctrl_reference(ctrl, 0.0, 0.0, arm_ref, 0.0, r, ref, msg, size);
    if (st != WAC_CTRL_OK) return st;
    for (int k = 0; k < 6; ++k) e[k] = x[k] - plan[k];
    gain_product(ctrl, arm_ref, e, ke);
    memcpy(inputs, x, 6 * sizeof(double));
    inputs[6] = arm_ref;
    memcpy(inputs + 7, plan, 6 * sizeof(double));
    memcpy(inputs + 13, u_ff, 2 * sizeof(double));
    const double planned[3] = {plan[1], plan[1] + plan[2], ref[2]};
    return finish(ctrl, u_ff[0] - ke[0], u_ff[1] - ke[1], planned, IN, inputs, 15, out, msg,
                  size);
}
