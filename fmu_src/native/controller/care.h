/* Continuous-time algebraic Riccati equation for the WAcrobot LQR design (libc + libm only).
 *
 *     A' P + P A - P B R^-1 B' P + Q = 0,   K = R^-1 B' P,
 *
 * for the 6-state, 2-input linearisation, solved at every grid point of the gain schedule.
 * Method (see care.c): the matrix sign function of the 12x12 Hamiltonian with determinant
 * scaling gives the stabilising solution; Newton-Kleinman steps (a 36x36 Lyapunov solve each)
 * then polish it to rounding level; the result is accepted only if the ARE residual is small and
 * the closed loop A - B K is asymptotically stable (checked with the sign function of A - B K).
 */
#ifndef WAC_CARE_H
#define WAC_CARE_H

#define WAC_CARE_N 6   /* states */
#define WAC_CARE_M 2   /* inputs */

/* Outcome of wac_care_solve. */
typedef enum {
    WAC_CARE_OK = 0,
    WAC_CARE_SIGN_SINGULAR,       /* the Hamiltonian (or an iterate) is singular: an
                                     eigenvalue on the imaginary axis, i.e. a mode that is not
                                     stabilisable or not seen by Q */
    WAC_CARE_SIGN_NO_CONVERGENCE, /* the sign iteration did not converge (same cause, nearly) */
    WAC_CARE_SUBSPACE_SINGULAR,   /* the stable invariant subspace has no graph form [I; P] */
    WAC_CARE_RESIDUAL,            /* the solution does not satisfy the ARE to the tolerance */
    WAC_CARE_UNSTABLE             /* A - B K is not asymptotically stable */
} wac_care_status;

/* Diagnostics of one solve (for tests and logs). */
typedef struct {
    int sign_iterations;      /* scaled Newton iterations of the Hamiltonian's sign function */
    int newton_steps;         /* Newton-Kleinman refinement steps taken */
    double residual;          /* relative ARE residual ||res||_1 / (sum of the terms' norms) */
} wac_care_info;

/* Solve the CARE for row-major A (6x6), B (6x2), Q (6x6, symmetric PSD), R = diag(r[0], r[1])
 * (both > 0). On success writes P (6x6, symmetric) and K (2x6, row-major) and returns
 * WAC_CARE_OK; otherwise P and K are unspecified. info may be NULL. */
wac_care_status wac_care_solve(const double A[36], const double B[12], const double Q[36],
                               const double r[2], double P[36], double K[12],
                               wac_care_info *info);

/* One-phrase explanation of a status (static string). */
const char *wac_care_status_text(wac_care_status status);

#endif
