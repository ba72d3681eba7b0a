/* FMI-agnostic core of the native WAcrobotController: parameter validation, gain-schedule
 * design, manifold references and the tracking law. C99, libc + libm only.
 *
 * The same law as the pythonfmu controller (controller/law.py, schedule.py, reference.py,
 * plant/equilibrium.py), parameter for parameter:
 *   - references from the equilibrium manifold for tracked_arm 1 (theta2 tracked, eq. 14) and
 *     2 (theta3_abs tracked, eq. 18), principal arcsin branch, chain-rule rate references and
 *     the feed-forward elbow torque tau2_eq (eqs. 13, 17);
 *   - at every point of a uniform grid on the tracked angle: exact linearisation with the
 *     generated wac_jacobians, LQR gain K = R^-1 B' P from the Riccati solver in care.c;
 *   - u = u_eq(sigma) - K(sigma) (x - x_ref), K linearly interpolated in sigma = arm_ref and
 *     held at the end values outside the grid; optional saturation.
 * The manifold constants, feasible ranges and design points come from the generated equations
 * (fmu_src/native/generated, printed from plant/), so the physics stays written once.
 */
#ifndef WAC_CONTROLLER_CORE_H
#define WAC_CONTROLLER_CORE_H

#include <stddef.h>

#define WAC_CTRL_NPARAM 12          /* design model m1 m2 m3 l1 l2 l3 lc2 lc3 I1 I2 I3 g */
#define WAC_CTRL_MAX_POINTS 2001    /* controller.schedule.MAX_POINTS */
#define WAC_CTRL_DEFAULT_POINTS 25  /* controller.schedule.DEFAULT_POINTS */
#define WAC_CTRL_NO_LIMIT 1e9       /* a torque limit at or above this [N.m] means no limit */
#define WAC_CTRL_MESSAGE 1024       /* size of the message buffers the functions fill */

/* The parameters of the controller FMU, with the FMU's meaning. */
typedef struct {
    double design[WAC_CTRL_NPARAM];  /* design model, plant.PARAMETER_NAMES order */
    int wheel_reaction;              /* design model: wheel-motor reaction on the first arm */
    int tracked_arm;                 /* 1 = theta2, 2 = theta3_abs */
    double Q[6];                     /* diagonal state weights (>= 0) */
    double R[2];                     /* diagonal input weights (> 0) */
    double schedule_min, schedule_max;  /* [rad]; 0 and 0 with points > 1 = default range */
    int schedule_points;             /* 1..WAC_CTRL_MAX_POINTS */
    double tau1_max, tau2_max;       /* [N.m] > 0; >= WAC_CTRL_NO_LIMIT = no limit */
} wac_ctrl_params;

typedef enum {
    WAC_CTRL_OK = 0,
    WAC_CTRL_INVALID_PARAMETER = 1,   /* the message names the parameter */
    WAC_CTRL_DESIGN_FAILED = 2,       /* the message names the grid point */
    WAC_CTRL_INFEASIBLE_REFERENCE = 3,/* arm_ref (or its rate) has no equilibrium */
    WAC_CTRL_NO_MEMORY = 4,
    WAC_CTRL_NONFINITE_OUTPUT = 5     /* huge inputs overflowed the law (outputs not written) */
} wac_ctrl_status;

/* A designed controller. Zero-initialise before the first wac_ctrl_design. */
typedef struct {
    int ready;                       /* 1 after a successful design */
    wac_ctrl_params params;          /* the parameter set the table was designed for */
    int tracked_arm;
    double c;                        /* parameter C = (m3 l2 + m2 lc2) / (m3 lc3), eq. 15 */
    double limit;                    /* largest |tracked angle| with an equilibrium [rad] */
    double inv_l1;                   /* 1 / wheel radius */
    double first_moment_g;           /* (m3 l2 + m2 lc2) g, eq. 13 */
    double second_moment_g;          /* m3 lc3 g, eq. 17 */
    double tau1_max, tau2_max;       /* effective limits (INFINITY = none) */
    int saturate;
    double schedule_min, schedule_max;  /* effective grid range [rad] */
    int points;                      /* grid points */
    int intervals;                   /* interpolation intervals (1 for a fixed gain) */
    double inv_spacing;              /* intervals / (max - min), 0 for a fixed gain */
    double *grid;                    /* points */
    double *gains;                   /* points x 12: K (2x6, row-major) at each grid point */
    double *base;                    /* intervals x 12: K at the interval's left end */
    double *delta;                   /* intervals x 12: K(right) - K(left) */
    int max_sign_iterations;         /* design diagnostics over the grid */
    int max_newton_steps;
    double max_residual;
} wac_ctrl;

/* A zero-initialised controller on the heap (NULL if out of memory); wac_ctrl_destroy frees
 * it and its table. */
wac_ctrl *wac_ctrl_create(void);
void wac_ctrl_destroy(wac_ctrl *ctrl);

/* The pythonfmu controller's start values (Table 2, the paper's Q and R, default schedule,
 * no torque limits, tracked_arm 1, no wheel reaction). */
void wac_ctrl_default_params(wac_ctrl_params *params);

/* Validate the parameters and design the gain table. On success the controller holds the new
 * table (an old one is released); on failure it keeps whatever it had and msg (may be NULL)
 * receives a one-line reason naming the parameter or the grid point. */
wac_ctrl_status wac_ctrl_design(wac_ctrl *ctrl, const wac_ctrl_params *params,
                                char *msg, size_t msg_size);

/* 1 if both parameter sets are identical (the table need not be redesigned). */
int wac_ctrl_same_params(const wac_ctrl_params *a, const wac_ctrl_params *b);

/* Release the gain table (ctrl becomes not ready). */
void wac_ctrl_release(wac_ctrl *ctrl);

/* The reference for wheel position/velocity [m, m/s] and the tracked angle/rate [rad, rad/s]:
 * state[6] (theta3, omega3 relative) and ref[3] = (theta2_ref, theta3_abs_ref, tau2_eq).
 * WAC_CTRL_INFEASIBLE_REFERENCE (msg says why) if arm_ref has no equilibrium. */
wac_ctrl_status wac_ctrl_reference(const wac_ctrl *ctrl, double x_ref, double v_ref,
                                   double arm_ref, double arm_rate_ref, double state[6],
                                   double ref[3], char *msg, size_t msg_size);

/* The control law: x[6] measured state, refs[4] = (x_ref, v_ref, arm_ref, arm_rate_ref);
 * out[5] = (tau1, tau2, theta2_ref, theta3_abs_ref, tau2_eq). out is untouched on failure:
 * WAC_CTRL_INFEASIBLE_REFERENCE, or WAC_CTRL_NONFINITE_OUTPUT when finite but huge inputs
 * overflow the law (the message names the outputs and all inputs). */
wac_ctrl_status wac_ctrl_output(const wac_ctrl *ctrl, const double x[6], const double refs[4],
                                double out[5], char *msg, size_t msg_size);

/* The dynamic mode (controller.TrackingController.compute_dynamic): u = u_ff - K(sigma)
 * (x - x_plan) with sigma = arm_ref; out[5] = (tau1, tau2, theta2_plan, theta3_abs_plan,
 * tau2_eq at arm_ref). Same saturation and refusals as wac_ctrl_output. */
wac_ctrl_status wac_ctrl_output_dynamic(const wac_ctrl *ctrl, const double x[6],
                                        const double plan[6], const double u_ff[2],
                                        double arm_ref, double out[5], char *msg, size_t size);

/* The swing-up mode (controller.TrackingController.compute_swingup). row[20] is one plan row:
 * planned state (6), feed-forward torques (2), time-varying gain K (12, row-major). *caught is
 * the latch: updated first from x with the hysteresis enter[3] / leave[3] = (angle [rad], rate
 * [rad/s], wheel position [m]) of controller.swingup.catch_update; then caught: the upright LQR
 * (wac_ctrl_output at x_ref on the state with theta2, theta3 wrapped to [-pi, pi)); out[2..3]
 * the upright held; otherwise u = u_ff - K (x - x_plan), out[2..3] the planned angles, out[4]
 * = 0. Same saturation and refusals as wac_ctrl_output (the latch is kept on a refusal). */
wac_ctrl_status wac_ctrl_output_swingup(const wac_ctrl *ctrl, const double x[6],
                                        const double row[20], double x_ref,
                                        const double enter[3], const double leave[3],
                                        int *caught, double out[5], char *msg, size_t size);

/* x wrapped to [-pi, pi) as Python's (x + pi) % (2 pi) - pi rounds it. */
double wac_wrap_angle(double x);

/* K(sigma) (2x6, row-major), interpolated and clamped exactly as the law uses it. */
void wac_ctrl_gain(const wac_ctrl *ctrl, double sigma, double K[12]);

/* The designed table: returns the number of grid points (0 if not ready) and, if not NULL,
 * the grid (points) and the gains (points x 12, K row-major at each point). */
int wac_ctrl_table(const wac_ctrl *ctrl, const double **grid, const double **gains);

/* Name of the design-model parameter i (0..11), e.g. "m1". */
const char *wac_ctrl_parameter_name(int i);

#endif
