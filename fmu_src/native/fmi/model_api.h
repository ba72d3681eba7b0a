/* What a model implements to become a native FMI 2.0 and FMI 3.0 FMU (ME and/or CS).
 *
 * The shared layer owns everything FMI: the version-neutral core (fmi_layer.c: instance
 * memory, logging, get/set with validation, FMU state get/set/serialize, stepping) and one thin
 * shim per FMI version (fmi2/fmi2_functions.c, fmi3/fmi3_functions.c: the exported API and that
 * version's table of which call is allowed in which state). The same model source builds both
 * versions; it never sees an FMI type. A model supplies one `const WacModel wac_model`
 * and keeps its variables in the instance's value arrays, indexed by value reference:
 *
 *   wac_real(inst)[vr]   every Real (parameters, inputs, outputs, locals)
 *   wac_int(inst)[vr]    every Integer and Boolean (Booleans as 0/1)
 *
 * The value references, names, kinds and start values come from the generated
 * `<ModelIdentifier>_variables.h` (scenarios/packaging/codegen.py writes it from the pythonfmu
 * slave's declarations, so both flavours have the same interface), e.g. VR_tau1.
 *
 * Names below are FMI 2.0's; FMI 3.0's are the same calls (SetFloat64, SetInt32, ...;
 * fmi3EnterInitializationMode carries the start time).
 * What the layer guarantees before calling the model:
 *  - setReal/setInteger/setBoolean: finite Reals only; never on outputs (or locals); never on
 *    fixed parameters after initialisation; Booleans stored as 0/1. Refusals are fmi2Error with
 *    a log message naming the variable; the stored value is kept.
 *  - initialize() is called once at fmi2ExitInitializationMode, with every parameter finite.
 *  - do_step() only after a successful initialize(), with 0 < h and t finite.
 *
 * FMU state (fmi2GetFMUstate / SerializeFMUstate): the layer saves the value arrays, its own
 * state-machine state and the model's `data` block (data_size bytes, copied byte for byte:
 * plain values only, NO POINTERS). Caches a model can rebuild from parameters (e.g. a gain
 * table) belong in `*wac_cache(inst)` (never saved; freed through free_cache, see
 * keep_cache_on_reset); after a state
 * is restored the layer calls restored(), where the model rebuilds them if needed and checks
 * that the state is one it can run (WAC_ERROR refuses it: the layer then puts the previous
 * state back, so a refused fmi2SetFMUstate changes nothing).
 *
 * Every callback returns WAC_OK, or WAC_DISCARD / WAC_ERROR after logging why with
 * wac_log(inst, WAC_ERROR, ...) (the message always reaches the host's logger).
 */
#ifndef WACROBOT_MODEL_API_H
#define WACROBOT_MODEL_API_H

#include <stddef.h>

typedef enum { WAC_REAL, WAC_INTEGER, WAC_BOOLEAN } WacType;
typedef enum { WAC_PARAMETER, WAC_INPUT, WAC_OUTPUT, WAC_LOCAL } WacCausality;
typedef enum { WAC_FIXED, WAC_TUNABLE, WAC_DISCRETE, WAC_CONTINUOUS } WacVariability;

/* Status of a model callback, in increasing severity (mapped to fmi2OK/Warning/Discard/Error). */
typedef enum { WAC_OK = 0, WAC_WARNING = 1, WAC_DISCARD = 2, WAC_ERROR = 3 } WacStatus;

typedef struct {
    const char *name;
    WacType type;
    WacCausality causality;
    WacVariability variability;
    double start;            /* Integers and Booleans: exact small integers */
} WacVariable;

typedef struct WacInstance WacInstance;   /* owned by the layer */

/* -- what the layer offers the model --------------------------------------------------------- */
double *wac_real(WacInstance *inst);
int *wac_int(WacInstance *inst);
void *wac_data(WacInstance *inst);          /* the model's data block (data_size bytes, zeroed) */
void **wac_cache(WacInstance *inst);        /* the model's unsaved cache pointer (NULL at first) */
const char *wac_instance_name(const WacInstance *inst);
double wac_start_time(const WacInstance *inst);   /* from fmi2SetupExperiment (0 by default) */
/* The FMI call a model callback runs in ("fmi2GetDirectionalDerivative",
 * "fmi3GetDirectionalDerivative", ...): for messages, so that they name the host's call. */
const char *wac_call_name(const WacInstance *inst);
int wac_is_initialized(const WacInstance *inst);   /* after a successful initialize() */
/* The FMU's resources folder as a file-system path (FMI 2.0: from fmuResourceLocation, a file:
 * URI; FMI 3.0: resourcePath), without a trailing slash; "" if the host gave none (FMI 2.0: or
 * not a file: URI). */
const char *wac_resource_dir(const WacInstance *inst);
/* printf-style; reaches the host's logger for every status (no debug flag needed). The layer
 * starts the message with the FMI call the callback answers ("fmi3DoStep: ..."): a model
 * does not name the call or the instance itself. */
void wac_log(WacInstance *inst, WacStatus status, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* -- what the model provides ------------------------------------------------------------------ */
typedef struct {
    const char *model_identifier;
    const char *guid;                  /* must equal the modelDescription.xml guid */
    const WacVariable *variables;      /* index = value reference */
    unsigned n_variables;
    size_t data_size;                  /* bytes of the model's saved data block (may be 0) */

    /* Co-simulation and/or Model Exchange support. */
    int has_cs, has_me;
    unsigned n_states;                 /* ME continuous states (0 without ME) */
    unsigned n_event_indicators;       /* always 0 here */

    /* fmi2ExitInitializationMode: validate every parameter (log the one that is wrong and
     * return WAC_ERROR), set up, set the initial state and outputs. */
    WacStatus (*initialize)(WacInstance *inst);
    /* Initialisation mode: the host reads outputs before exitInitializationMode (libcosim
     * does); compute them from the current parameters/inputs if possible. Failures are
     * reported as warnings, the verdict comes at exitInitializationMode. May be NULL. */
    WacStatus (*initial_outputs)(WacInstance *inst);
    /* CS: advance from t by h (> 0); on WAC_DISCARD the model keeps its last good state. */
    WacStatus (*do_step)(WacInstance *inst, double t, double h);

    /* ME (may be NULL when has_me = 0). The layer keeps time; states live in the model. */
    void (*get_states)(WacInstance *inst, double x[]);
    void (*set_states)(WacInstance *inst, const double x[]);
    /* Outputs and derivatives from the current states and inputs at time t. */
    WacStatus (*derivatives)(WacInstance *inst, double t, double dx[]);
    /* Outputs (dependent Reals) from the current states and inputs (ME fmi2GetReal). */
    void (*update_outputs)(WacInstance *inst);
    /* Optional: directional derivative dv_unknown = d(unknown)/d(known) * dv_known. */
    WacStatus (*directional_derivative)(WacInstance *inst, const unsigned vr_unknown[],
                                        size_t n_unknown, const unsigned vr_known[],
                                        size_t n_known, const double dv_known[],
                                        double dv_unknown[]);

    /* After fmi2SetFMUstate/DeSerializeFMUstate (values and data block restored). May be NULL. */
    WacStatus (*restored)(WacInstance *inst);
    /* Free *wac_cache(inst) (called at fmi2FreeInstance, and at fmi2Reset unless
     * keep_cache_on_reset). May be NULL. */
    void (*free_cache)(WacInstance *inst);
    /* 1: fmi2Reset/fmi3Reset keeps *wac_cache(inst) for the next initialisation. Only for a
     * cache that is a pure function of the parameters and checked against them before every
     * use (the controller's gain table: a sweep whose runs share the design inputs then
     * designs once per instance, not once per run). 0: the reset frees it. */
    int keep_cache_on_reset;

    /* CS with direct feedthrough (1): the outputs are functions of the current inputs and
     * parameters; after initialisation the layer calls update_outputs() before a get that
     * follows any set (as for ME). 0: CS outputs change only in do_step. */
    int cs_direct_feedthrough;
} WacModel;

/* The one model of a binary: defined by the model source, used by fmi_layer.c. */
extern const WacModel wac_model;

#endif
