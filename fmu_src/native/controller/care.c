/* Continuous-time algebraic Riccati equation solver for the WAcrobot controller (see care.h).
 *
 * Why this method: the FMU must need nothing but libc and libm, so no LAPACK. For a 6-state,
 * 2-input system the matrix sign function of the Hamiltonian needs only LU factorisations of a
 * 12x12 matrix (Roberts 1971; Byers 1987 for the determinant scaling), converges quadratically
 * and needs no stabilising initial gain. Its accuracy is limited by the conditioning of the
 * Hamiltonian, so Newton-Kleinman steps (Kleinman 1968) started from its solution, each a
 * Lyapunov equation solved as a 36x36 linear system, bring the solution to rounding level.
 *
 * All matrices are dense, row-major, at most 36x36; work arrays live on the stack.
 */
#include "care.h"

#include <float.h>
#include <math.h>
#include <string.h>

#define N WAC_CARE_N
#define M WAC_CARE_M
#define H2 (2 * N)          /* Hamiltonian size */
#define NN (N * N)          /* Lyapunov unknowns */
#define MAX_DIM NN

/* The sign iteration stops when an update changes the iterate by less than this (relative,
 * 1-norm); quadratic convergence makes the next update rounding-sized, so one more is taken. */
#define SIGN_TOL 1e-12
#define SIGN_MAX_ITER 100
/* Determinant scaling is dropped once the iteration is this close (it would slow the final
 * quadratic phase). */
#define SCALING_OFF 1e-2
#define NEWTON_MAX_STEPS 4
/* Newton-Kleinman stops when a step changes P by less than this (relative, entrywise sum). */
#define NEWTON_TOL 1e-13
/* Accept a solution whose relative ARE residual is below this (rounding gives ~1e-15). */
#define RESIDUAL_TOL 1e-9
/* A - B K counts as stable if its sign function is -I to this accuracy. */
#define STABLE_TOL 1e-8

/* ---- small dense linear algebra ------------------------------------------------------------ */

/* LU factorisation with partial pivoting, in place (a is n x n). Returns 0, or -1 if a pivot is
 * exactly zero or not finite. log_abs_det receives log|det a| (may be NULL). */
static int lu_factor(double *a, int n, int *piv, double *log_abs_det)
{
    double logdet = 0.0;
    for (int k = 0; k < n; ++k) {
        int p = k;
        double best = fabs(a[k * n + k]);
        for (int i = k + 1; i < n; ++i) {
            double v = fabs(a[i * n + k]);
            if (v > best) { best = v; p = i; }
        }
        if (!(best > 0.0) || !isfinite(best)) return -1;
        piv[k] = p;
        if (p != k) {
            for (int j = 0; j < n; ++j) {
                double t = a[k * n + j]; a[k * n + j] = a[p * n + j]; a[p * n + j] = t;
            }
        }
        logdet += log(best);
        double inv = 1.0 / a[k * n + k];
        for (int i = k + 1; i < n; ++i) {
            double l = a[i * n + k] * inv;
            a[i * n + k] = l;
            if (l != 0.0)
                for (int j = k + 1; j < n; ++j) a[i * n + j] -= l * a[k * n + j];
        }
    }
    if (log_abs_det) *log_abs_det = logdet;
    return 0;
}

/* Solve (LU) x = b in place for one right-hand side. */
static void lu_solve(const double *lu, int n, const int *piv, double *b)
{
    for (int k = 0; k < n; ++k) {
        if (piv[k] != k) { double t = b[k]; b[k] = b[piv[k]]; b[piv[k]] = t; }
    }
    for (int i = 1; i < n; ++i) {
        double s = b[i];
        for (int j = 0; j < i; ++j) s -= lu[i * n + j] * b[j];
        b[i] = s;
    }
    for (int i = n - 1; i >= 0; --i) {
        double s = b[i];
        for (int j = i + 1; j < n; ++j) s -= lu[i * n + j] * b[j];
        b[i] = s / lu[i * n + i];
    }
}

/* inv = a^-1 (n x n). Returns 0 or -1 (singular). */
static int invert(const double *a, int n, double *inv, double *log_abs_det)
{
    double lu[H2 * H2];
    int piv[H2];
    double col[H2];
    memcpy(lu, a, sizeof(double) * (size_t)(n * n));
    if (lu_factor(lu, n, piv, log_abs_det) != 0) return -1;
    for (int j = 0; j < n; ++j) {
        for (int i = 0; i < n; ++i) col[i] = (i == j) ? 1.0 : 0.0;
        lu_solve(lu, n, piv, col);
        for (int i = 0; i < n; ++i) inv[i * n + j] = col[i];
    }
    return 0;
}

static double norm1(const double *a, int rows, int cols)
{
    double best = 0.0;
    for (int j = 0; j < cols; ++j) {
        double s = 0.0;
        for (int i = 0; i < rows; ++i) s += fabs(a[i * cols + j]);
        if (s > best) best = s;
    }
    return best;
}

/* Matrix sign function by the scaled Newton iteration Z <- (c Z + (c Z)^-1) / 2, in place.
 * Returns WAC_CARE_OK, WAC_CARE_SIGN_SINGULAR or WAC_CARE_SIGN_NO_CONVERGENCE. */
static wac_care_status matrix_sign(double *z, int n, int *iterations)
{
    double zinv[H2 * H2];
    int scaling = 1, extra = 0;
    for (int it = 1; it <= SIGN_MAX_ITER; ++it) {
        double logdet;
        if (invert(z, n, zinv, &logdet) != 0) { *iterations = it; return WAC_CARE_SIGN_SINGULAR; }
        /* c = |det Z|^(-1/n): the determinant scaling that brings the eigenvalues' geometric
         * mean to 1 (computed from log|det| so that it cannot overflow). */
        double c = scaling ? exp(-logdet / n) : 1.0;
        if (!isfinite(c) || !(c > 0.0)) c = 1.0;
        double diff = 0.0, norm = 0.0;
        for (int j = 0; j < n; ++j) {
            double dcol = 0.0, ncol = 0.0;
            for (int i = 0; i < n; ++i) {
                double old = z[i * n + j];
                double v = 0.5 * (c * old + zinv[i * n + j] / c);
                dcol += fabs(v - old);
                ncol += fabs(v);
                z[i * n + j] = v;
            }
            if (dcol > diff) diff = dcol;
            if (ncol > norm) norm = ncol;
        }
        if (!isfinite(norm)) { *iterations = it; return WAC_CARE_SIGN_NO_CONVERGENCE; }
        if (extra) { *iterations = it; return WAC_CARE_OK; }
        if (diff <= SIGN_TOL * norm) extra = 1;           /* one more, unscaled */
        if (diff <= SCALING_OFF * norm) scaling = 0;
    }
    *iterations = SIGN_MAX_ITER;
    return WAC_CARE_SIGN_NO_CONVERGENCE;
}

/* Householder least squares: minimise ||a x - b|| for a (rows x cols, rows >= cols) and
 * cols right-hand sides b (rows x nrhs); x (cols x nrhs). Returns 0 or -1 (rank deficient). */
static int least_squares(double *a, int rows, int cols, double *b, int nrhs, double *x)
{
    double rdiag[N];
    for (int k = 0; k < cols; ++k) {
        double s = 0.0;
        for (int i = k; i < rows; ++i) s += a[i * cols + k] * a[i * cols + k];
        double alpha = sqrt(s);
        if (!(alpha > 0.0)) return -1;
        if (a[k * cols + k] > 0.0) alpha = -alpha;
        /* v = a_k - alpha e_k stored in column k; H = I - v v' / (v' v / 2) */
        a[k * cols + k] -= alpha;
        double vtv = 0.0;
        for (int i = k; i < rows; ++i) vtv += a[i * cols + k] * a[i * cols + k];
        rdiag[k] = alpha;
        if (vtv == 0.0) continue;
        for (int j = k + 1; j < cols; ++j) {
            double d = 0.0;
            for (int i = k; i < rows; ++i) d += a[i * cols + k] * a[i * cols + j];
            d *= 2.0 / vtv;
            for (int i = k; i < rows; ++i) a[i * cols + j] -= d * a[i * cols + k];
        }
        for (int j = 0; j < nrhs; ++j) {
            double d = 0.0;
            for (int i = k; i < rows; ++i) d += a[i * cols + k] * b[i * nrhs + j];
            d *= 2.0 / vtv;
            for (int i = k; i < rows; ++i) b[i * nrhs + j] -= d * a[i * cols + k];
        }
    }
    double scale = 0.0;
    for (int k = 0; k < cols; ++k) if (fabs(rdiag[k]) > scale) scale = fabs(rdiag[k]);
    for (int k = 0; k < cols; ++k)
        if (!(fabs(rdiag[k]) > 1e3 * DBL_EPSILON * scale)) return -1;
    for (int j = 0; j < nrhs; ++j)
        for (int i = cols - 1; i >= 0; --i) {
            double s = b[i * nrhs + j];
            for (int l = i + 1; l < cols; ++l) s -= a[i * cols + l] * x[l * nrhs + j];
            x[i * nrhs + j] = s / rdiag[i];
        }
    return 0;
}

/* ---- Riccati pieces ------------------------------------------------------------------------ */

/* G = B R^-1 B' (6x6). */
static void gain_weight(const double *B, const double *r, double *G)
{
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
            double s = 0.0;
            for (int k = 0; k < M; ++k) s += B[i * M + k] * B[j * M + k] / r[k];
            G[i * N + j] = s;
        }
}

/* K = R^-1 B' P (2x6). */
static void gain(const double *B, const double *r, const double *P, double *K)
{
    for (int k = 0; k < M; ++k)
        for (int j = 0; j < N; ++j) {
            double s = 0.0;
            for (int i = 0; i < N; ++i) s += B[i * M + k] * P[i * N + j];
            K[k * N + j] = s / r[k];
        }
}

/* res = A'P + PA - P G P + Q (the terms cancel to rounding level: accumulated in long double
 * so that the residual measures the solution, not its own evaluation); returns the scale
 * ||Q|| + 2 ||A|| ||P|| + ||G|| ||P||^2 (1-norms) of the standard relative residual: rounding
 * P to double alone gives a residual of eps times this scale. */
static double are_terms(const double *A, const double *G, const double *Q, const double *P,
                        double *res)
{
    long double pg[NN];
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
            long double u = 0.0L;
            for (int k = 0; k < N; ++k) u += (long double)P[i * N + k] * G[k * N + j];
            pg[i * N + j] = u;
        }
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
            long double s = 0.0L, a = 0.0L;
            for (int k = 0; k < N; ++k) s += pg[i * N + k] * P[k * N + j];
            for (int k = 0; k < N; ++k)
                a += (long double)A[k * N + i] * P[k * N + j]
                     + (long double)P[i * N + k] * A[k * N + j];
            res[i * N + j] = (double)(a - s + Q[i * N + j]);
        }
    double np = norm1(P, N, N);
    return norm1(Q, N, N) + 2.0 * norm1(A, N, N) * np + norm1(G, N, N) * np * np;
}

/* Relative ARE residual ||A'P + PA - P G P + Q||_1 / (||Q|| + 2 ||A|| ||P|| + ||G|| ||P||^2). */
static double are_residual(const double *A, const double *G, const double *Q, const double *P)
{
    double res[NN];
    double scale = are_terms(A, G, Q, P, res);
    if (!(scale > 0.0)) return norm1(res, N, N) > 0.0 ? INFINITY : 0.0;
    return norm1(res, N, N) / scale;
}

/* Solve the Lyapunov equation Ac' X + X Ac + C = 0 (C symmetric) as a 36x36 linear system,
 * in long double: the vectorised operator is much worse conditioned than the equation itself
 * (5e8 at the upright point of Table 2), and the extra precision of x86's 80-bit long double
 * keeps the solution at double rounding level. Returns 0, or -1 if singular. */
static int lyapunov(const double *Ac, const double *C, double *X)
{
    static const int n = NN;
    long double L[NN * NN], rhs[NN];
    for (int i = 0; i < NN * NN; ++i) L[i] = 0.0L;
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
            int row = i * N + j;
            for (int k = 0; k < N; ++k) {
                L[row * NN + k * N + j] += Ac[k * N + i];   /* (Ac' X)_ij */
                L[row * NN + i * N + k] += Ac[k * N + j];   /* (X Ac)_ij */
            }
            rhs[row] = -(long double)C[row];
        }
    for (int k = 0; k < n; ++k) {             /* LU with partial pivoting */
        int p = k;
        long double best = fabsl(L[k * n + k]);
        for (int i = k + 1; i < n; ++i)
            if (fabsl(L[i * n + k]) > best) { best = fabsl(L[i * n + k]); p = i; }
        if (!(best > 0.0L) || !isfinite((double)best)) return -1;
        if (p != k) {
            for (int j = 0; j < n; ++j) {
                long double t = L[k * n + j]; L[k * n + j] = L[p * n + j]; L[p * n + j] = t;
            }
            long double t = rhs[k]; rhs[k] = rhs[p]; rhs[p] = t;
        }
        for (int i = k + 1; i < n; ++i) {
            long double l = L[i * n + k] / L[k * n + k];
            if (l == 0.0L) continue;
            for (int j = k + 1; j < n; ++j) L[i * n + j] -= l * L[k * n + j];
            rhs[i] -= l * rhs[k];
        }
    }
    for (int i = n - 1; i >= 0; --i) {
        long double s = rhs[i];
        for (int j = i + 1; j < n; ++j) s -= L[i * n + j] * rhs[j];
        rhs[i] = s / L[i * n + i];
    }
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j)
            X[i * N + j] = (double)(0.5L * (rhs[i * N + j] + rhs[j * N + i]));
    return 0;
}

/* Closed loop Ac = A - B K. */
static void closed_loop(const double *A, const double *B, const double *K, double *Ac)
{
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
            double s = A[i * N + j];
            for (int k = 0; k < M; ++k) s -= B[i * M + k] * K[k * N + j];
            Ac[i * N + j] = s;
        }
}

/* Asymptotic stability of Ac: sign(Ac) = -I exactly when every eigenvalue has Re < 0. */
static int is_stable(const double *Ac)
{
    double z[NN];
    int iterations;
    memcpy(z, Ac, sizeof z);
    if (matrix_sign(z, N, &iterations) != WAC_CARE_OK) return 0;
    for (int i = 0; i < N; ++i) z[i * N + i] += 1.0;
    return norm1(z, N, N) <= STABLE_TOL;
}

wac_care_status wac_care_solve(const double A[36], const double B[12], const double Q[36],
                               const double r[2], double P[36], double K[12],
                               wac_care_info *info)
{
    wac_care_info local = {0, 0, INFINITY};
    double G[NN], Z[H2 * H2];
    if (!info) info = &local;
    info->sign_iterations = info->newton_steps = 0;
    info->residual = INFINITY;

    /* Hamiltonian [[A, -G], [-Q, -A']]: its stable invariant subspace is span [I; P]. */
    gain_weight(B, r, G);
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
            Z[i * H2 + j] = A[i * N + j];
            Z[i * H2 + N + j] = -G[i * N + j];
            Z[(N + i) * H2 + j] = -Q[i * N + j];
            Z[(N + i) * H2 + N + j] = -A[j * N + i];
        }
    wac_care_status status = matrix_sign(Z, H2, &info->sign_iterations);
    if (status != WAC_CARE_OK) return status;

    /* (W + I) [I; P] = 0  ->  [W12; W22 + I] P = -[W11 + I; W21] (12x6 least squares). */
    double lhs[H2 * N], rhs[H2 * N];
    for (int i = 0; i < H2; ++i)
        for (int j = 0; j < N; ++j) {
            lhs[i * N + j] = Z[i * H2 + N + j] + ((i == N + j) ? 1.0 : 0.0);
            rhs[i * N + j] = -(Z[i * H2 + j] + ((i == j) ? 1.0 : 0.0));
        }
    if (least_squares(lhs, H2, N, rhs, N, P) != 0) return WAC_CARE_SUBSPACE_SINGULAR;
    for (int i = 0; i < N; ++i)
        for (int j = i + 1; j < N; ++j) {
            double s = 0.5 * (P[i * N + j] + P[j * N + i]);
            P[i * N + j] = P[j * N + i] = s;
        }
    info->residual = are_residual(A, G, Q, P);

    /* Newton-Kleinman polish: K = R^-1 B' P, P <- lyap(A - B K, Q + K' R K). Quadratic
     * convergence from the sign-function solution; stop when P stops changing. */
    for (int step = 1; step <= NEWTON_MAX_STEPS; ++step) {
        double Ac[NN], C[NN], X[NN];
        gain(B, r, P, K);
        closed_loop(A, B, K, Ac);
        for (int i = 0; i < N; ++i)
            for (int j = 0; j < N; ++j) {
                double s = Q[i * N + j];
                for (int k = 0; k < M; ++k) s += K[k * N + i] * r[k] * K[k * N + j];
                C[i * N + j] = s;
            }
        if (lyapunov(Ac, C, X) != 0) break;
        double change = 0.0;
        for (int i = 0; i < NN; ++i) change += fabs(X[i] - P[i]);
        double size = 0.0;
        for (int i = 0; i < NN; ++i) size += fabs(X[i]);
        memcpy(P, X, sizeof X);
        info->newton_steps = step;
        if (!(change > NEWTON_TOL * size)) break;
    }
    info->residual = are_residual(A, G, Q, P);
    double best_res = info->residual;
    gain(B, r, P, K);
    if (!(best_res <= RESIDUAL_TOL)) return WAC_CARE_RESIDUAL;
    double Ac[NN];
    closed_loop(A, B, K, Ac);
    if (!is_stable(Ac)) return WAC_CARE_UNSTABLE;
    return WAC_CARE_OK;
}

const char *wac_care_status_text(wac_care_status status)
{
    switch (status) {
    case WAC_CARE_OK: return "solved";
    case WAC_CARE_SIGN_SINGULAR:
        return "the Hamiltonian has an eigenvalue on the imaginary axis (a mode that is not "
               "stabilisable, or an unstable or marginal mode not seen by Q)";
    case WAC_CARE_SIGN_NO_CONVERGENCE:
        return "the matrix sign iteration did not converge (a Hamiltonian eigenvalue on or "
               "near the imaginary axis: is every unstable or marginal mode stabilisable and "
               "seen by Q?)";
    case WAC_CARE_SUBSPACE_SINGULAR:
        return "the stable invariant subspace of the Hamiltonian has no Riccati solution "
               "(not stabilisable or not detectable through Q)";
    case WAC_CARE_RESIDUAL:
        return "the Riccati solution does not satisfy the equation to 1e-9 (ill-conditioned "
               "design)";
    case WAC_CARE_UNSTABLE:
        return "the LQR closed loop is not asymptotically stable";
    }
    return "unknown Riccati status";
}
