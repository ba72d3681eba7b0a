/* The master's stepping loop in C (scenarios/engine/step_loop.py builds and drives it).
 *
 * The same operations, in the same order, as the Python loop of Master.step_all: per step k,
 * t = t0 + k h; per FMU (Gauss-Seidel: one FMU after the other; Jacobi: all inputs, then all
 * steps, then all outputs) the connection and external-input runs are copied into the value
 * buffer, fmi2SetReal of its inputs, fmi2DoStep(t, h), fmi2GetReal of its outputs (an FMI 3.0
 * unit: fmi3SetFloat64, fmi3DoStep, fmi3GetFloat64, the same arguments plus FMI 3.0's); after each
 * step the whole buffer is copied into the next history row. Every value is a copied double:
 * the results are bit-identical to the Python loop's (compiled with -ffp-contract=off, so that
 * t0 + k h is rounded as Python rounds it).
 *
 * The loop stops at the first call that does not return fmi2OK, at the first non-finite output,
 * or after an FMI 3.0 step that asked to terminate the simulation, and says where (step, unit, call, status, log count at the start of that step): the
 * Python side reports it exactly as its own loop does, and finishes the step itself after a
 * warning. Nothing here allocates, logs or knows the WAcrobot.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);
/* FMI 3.0's: the number of values after the values; the step's output flags and time. */
typedef int (*set_float64_fn)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*get_float64_fn)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*do_step3_fn)(void *, double, double, _Bool, _Bool *, _Bool *, _Bool *, double *);
/* Stored untyped (the version decides the type at the call). */
typedef void (*fmi_fn)(void);

/* One FMU instance of the run; offsets index the value buffer (doubles). */
typedef struct {
    void *component;
    fmi_fn set_real;
    fmi_fn do_step;
    fmi_fn get_real;
    const unsigned int *in_vr;
    long n_in, in_offset;
    const unsigned int *out_vr;
    long n_out, out_offset;
    const long *connections;      /* n_connections x (dst offset, src offset, length) */
    long n_connections;
    const long *externals;        /* n_externals x (dst offset, column in ext_block, length) */
    long n_externals;
    const double *ext_block;      /* (n_steps + 1) x ext_columns, row-major */
    long ext_columns;
    long fmi_version;             /* 2 or 3: which signatures the three functions have */
} Unit;

enum { CALL_SET = 1, CALL_STEP = 2, CALL_GET = 3, CALL_NON_FINITE = 4, CALL_TERMINATE = 5 };

static int set_inputs(const Unit *u, const double *values)
{
    const size_t n = (size_t)u->n_in;
    if (u->fmi_version == 3)
        return ((set_float64_fn)u->set_real)(u->component, u->in_vr, n, values + u->in_offset,
                                             n);
    return ((set_real_fn)u->set_real)(u->component, u->in_vr, n, values + u->in_offset);
}

static int get_outputs(const Unit *u, double *values)
{
    const size_t n = (size_t)u->n_out;
    if (u->fmi_version == 3)
        return ((get_float64_fn)u->get_real)(u->component, u->out_vr, n, values + u->out_offset,
                                             n);
    return ((get_real_fn)u->get_real)(u->component, u->out_vr, n, values + u->out_offset);
}

/* The step's status; *terminate is set when an FMI 3.0 FMU asks to end the simulation. */
static int step(const Unit *u, double t, double h, int *terminate)
{
    if (u->fmi_version == 3) {
        _Bool event = 0, stop = 0, early = 0;
        double last = t;
        const int st = ((do_step3_fn)u->do_step)(u->component, t, h, 1, &event, &stop, &early,
                                                 &last);
        *terminate = stop;
        return st;
    }
    return ((do_step_fn)u->do_step)(u->component, t, h, 1);
}

static void gather(const Unit *u, double *values, long k)
{
    for (long r = 0; r < u->n_connections; r++) {
        const long *c = u->connections + 3 * r;
        memmove(values + c[0], values + c[1], (size_t)c[2] * sizeof(double));
    }
    for (long r = 0; r < u->n_externals; r++) {
        const long *e = u->externals + 3 * r;
        memcpy(values + e[0], u->ext_block + k * u->ext_columns + e[1],
               (size_t)e[2] * sizeof(double));
    }
}

static int outputs_finite(const Unit *u, const double *values)
{
    const double *out = values + u->out_offset;
    for (long i = 0; i < u->n_out; i++)
        if (!isfinite(out[i]))
            return 0;
    return 1;
}

#define STOP(unit, call, st) \
    do { where[0] = k; where[1] = (unit); where[2] = (call); where[3] = (st); \
         where[4] = since; return 1; } while (0)

/* Steps k0 .. k1-1. history points at the row before step k0 (row k - k0 + 1 follows step k).
 * log_count, if not NULL, is the number of log records so far (incremented by the logger).
 * Returns 0 when done, 1 when stopped (where = step, unit, call, status, log count). */
int wacrobot_step_loop(const Unit *units, long n_units, int jacobi, double *values,
                       long n_values, double *history, double t0, double h, long k0, long k1,
                       const long *log_count, long *where)
{
    for (long k = k0; k < k1; k++) {
        const double t = t0 + (double)k * h;
        const long since = log_count ? *log_count : 0;
        int st;
        if (jacobi) {
            for (long i = 0; i < n_units; i++) {
                const Unit *u = units + i;
                gather(u, values, k);
                if (u->n_in && (st = set_inputs(u, values)) != 0)
                    STOP(i, CALL_SET, st);
            }
            for (long i = 0; i < n_units; i++) {
                int terminate = 0;
                if ((st = step(units + i, t, h, &terminate)) != 0)
                    STOP(i, CALL_STEP, st);
                if (terminate)
                    STOP(i, CALL_TERMINATE, 0);
            }
            for (long i = 0; i < n_units; i++) {
                const Unit *u = units + i;
                if (u->n_out) {
                    if ((st = get_outputs(u, values)) != 0)
                        STOP(i, CALL_GET, st);
                    if (!outputs_finite(u, values))
                        STOP(i, CALL_NON_FINITE, 0);
                }
            }
        } else {
            for (long i = 0; i < n_units; i++) {
                const Unit *u = units + i;
                int terminate = 0;
                gather(u, values, k);
                if (u->n_in && (st = set_inputs(u, values)) != 0)
                    STOP(i, CALL_SET, st);
                if ((st = step(u, t, h, &terminate)) != 0)
                    STOP(i, CALL_STEP, st);
                if (terminate)
                    STOP(i, CALL_TERMINATE, 0);
                if (u->n_out) {
                    if ((st = get_outputs(u, values)) != 0)
                        STOP(i, CALL_GET, st);
                    if (!outputs_finite(u, values))
                        STOP(i, CALL_NON_FINITE, 0);
                }
            }
        }
        memcpy(history + (k - k0 + 1) * n_values, values, (size_t)n_values * sizeof(double));
    }
    return 0;
}
