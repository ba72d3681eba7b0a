/* The version-neutral instance core of the native FMUs (fmi_layer.c), as the FMI shims see it.
 *
 * One core, one thin shim per FMI version (fmi2/fmi2_functions.c, fmi3/fmi3_functions.c), in
 * the spirit of modelica/Reference-FMUs (cosimulation.c beside fmi2Functions.c and
 * fmi3Functions.c). The core owns the instance (values, FMU state with its checked header,
 * logging, time keeping, validation) and does the work; a shim owns its version's API: the
 * exported functions, its table of which call is allowed in which state (WacCallRule[], the
 * single source of that version's rules), the host's logger signature and the types. A shim
 * checks a call against its table with wac_allowed() and then calls the core; the core never
 * includes an FMI header.
 *
 * Statuses: the core returns WacStatus, whose numbers are fmi2Status's and fmi3Status's
 * (OK 0, Warning 1, Discard 2, Error 3), so a shim casts.
 */
#ifndef WACROBOT_WAC_LAYER_H
#define WACROBOT_WAC_LAYER_H

#include <stddef.h>

#include "model_api.h"

/* -- the state machine ------------------------------------------------------------------------ */
typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,     /* CS: initialised, ready for doStep (FMI 3.0 Step Mode) */
    ST_EVENT = 1 << 3,             /* ME event mode */
    ST_CONTINUOUS = 1 << 4,        /* ME continuous-time mode */
    ST_TERMINATED = 1 << 5,
    ST_ERROR = 1 << 6              /* after a failed initialisation: reset, free, get, set state */
} LayerState;

#define ST_ANY (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_EVENT | \
                ST_CONTINUOUS | ST_TERMINATED | ST_ERROR)
#define ST_RUNNING (ST_STEP_COMPLETE | ST_EVENT | ST_CONTINUOUS)
#define ST_READABLE (ST_INITIALIZATION | ST_RUNNING | ST_TERMINATED | ST_ERROR)

typedef enum { WAC_CO_SIMULATION = 1, WAC_MODEL_EXCHANGE = 2 } WacInterface;

/* One row of a shim's table: the call's name, the states it is allowed in, the interface
 * (0 = both, WAC_CO_SIMULATION or WAC_MODEL_EXCHANGE only). */
typedef struct {
    const char *name;
    unsigned states;
    int interface;
} WacCallRule;

/* What the core needs to know of an FMI version. */
typedef struct {
    /* Hands one formatted message to the host's logger (status 0..4, the category a
     * <LogCategories> name). The FMI 2.0 logger is printf-like, the FMI 3.0 one is not. */
    void (*emit)(void (*logger)(void), void *environment, const char *instance_name,
                 int status, const char *category, const char *message);
    /* Names of calls the core's messages refer to. */
    const char *exit_initialization;   /* "fmi2ExitInitializationMode" */
    const char *setup_experiment;      /* where the stop time came from */
    const char *set_fmu_state;         /* "fmi2SetFMUstate" */
    /* The version's words in messages: "GUID" / "instantiationToken", and the type names
     * of WacType (FMI 2.0 Real, Integer, Boolean; FMI 3.0 Float64, Int32, Boolean). */
    const char *token_name;
    const char *type_names[3];
    /* 1 if the version has the independent variable `time` as a variable (FMI 3.0): its value
     * reference is wac_model.n_variables (after the model's), it reads as a Float64 and is
     * never settable. 0 for FMI 2.0. */
    int has_time_variable;
} WacApi;

/* -- instances ------------------------------------------------------------------------------- */
/* Validates the name, the GUID / instantiation token and the interface (logging why not
 * through `logger`), returns a fresh instance or NULL. `resource_dir` is a file-system path
 * (trailing separators are dropped) or NULL. */
WacInstance *wac_instantiate(const WacApi *api, void (*logger)(void), void *environment,
                             const char *call, const char *instance_name, WacInterface type,
                             const char *token, const char *resource_dir, int logging_on);
void wac_free_instance(WacInstance *inst);
/* file:///a/b%20c/ or file:/a/b/ or file://localhost/a/ -> /a/b c (malloc'd; "" otherwise). */
char *wac_resource_path_from_uri(const char *uri);

/* A valid instance pointer of ours, allowed to make the call of `rule` now? Logs and returns
 * 0 if not. Every shim function passes through here first. */
int wac_allowed(WacInstance *inst, const WacCallRule *rule);
/* As wac_allowed, for a pointer only (no state rule): 1 if it is a live instance of ours. */
int wac_is_instance(const WacInstance *inst);
WacInterface wac_interface(const WacInstance *inst);
unsigned wac_state(const WacInstance *inst);
double wac_time(const WacInstance *inst);
void wac_layer_log(WacInstance *inst, WacStatus status, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* -- the calls (the shim has checked the state) -------------------------------------------- */
WacStatus wac_set_debug_logging(WacInstance *inst, const char *call, int logging_on,
                                size_t n_categories, const char *const categories[]);
WacStatus wac_setup_experiment(WacInstance *inst, const char *call, double start_time,
                               int stop_time_defined, double stop_time);
WacStatus wac_enter_initialization_mode(WacInstance *inst);
WacStatus wac_exit_initialization_mode(WacInstance *inst);
WacStatus wac_terminate(WacInstance *inst);
WacStatus wac_reset(WacInstance *inst);

/* Value arrays: vr[] is checked (known, of `type`; the time variable reads as a Real). */
WacStatus wac_get_reals(WacInstance *inst, const char *call, const unsigned vr[], size_t nvr,
                        double value[]);
WacStatus wac_get_ints(WacInstance *inst, const char *call, const unsigned vr[], size_t nvr,
                       int value[], WacType type);
WacStatus wac_set_reals(WacInstance *inst, const char *call, const unsigned vr[], size_t nvr,
                        const double value[]);
WacStatus wac_set_ints(WacInstance *inst, const char *call, const unsigned vr[], size_t nvr,
                       const int value[], WacType type);
/* A type the model has no variables of (String, Float32, Binary, ...): nvr = 0 is OK. */
WacStatus wac_no_variables_of_type(WacInstance *inst, const char *call, size_t nvr,
                                   const char *type_name);

/* FMU state: one serialisation format for get/set and serialise/deserialise. */
WacStatus wac_get_fmu_state(WacInstance *inst, const char *call, void **state);
WacStatus wac_set_fmu_state(WacInstance *inst, const char *call, const void *state);
WacStatus wac_free_fmu_state(WacInstance *inst, const char *call, void **state);
WacStatus wac_serialized_fmu_state_size(WacInstance *inst, const char *call, const void *state,
                                        size_t *size);
WacStatus wac_serialize_fmu_state(WacInstance *inst, const char *call, const void *state,
                                  unsigned char out[], size_t size);
WacStatus wac_deserialize_fmu_state(WacInstance *inst, const char *call,
                                    const unsigned char in[], size_t size, void **state);

WacStatus wac_directional_derivative(WacInstance *inst, const char *call,
                                     const unsigned vr_unknown[], size_t n_unknown,
                                     const unsigned vr_known[], size_t n_known,
                                     const double dv_known[], double dv_unknown[]);

/* Co-Simulation: advance from t by h (the checks of FMI 2.0 4.2.2 / FMI 3.0 4.2.1). */
WacStatus wac_do_step(WacInstance *inst, const char *call, double t, double h);

/* Model Exchange. */
WacStatus wac_enter_event_mode(WacInstance *inst);
WacStatus wac_enter_continuous_time_mode(WacInstance *inst);
WacStatus wac_set_time(WacInstance *inst, const char *call, double time);
WacStatus wac_set_continuous_states(WacInstance *inst, const char *call, const double x[],
                                    size_t nx);
WacStatus wac_get_derivatives(WacInstance *inst, const char *call, double dx[], size_t nx);
WacStatus wac_get_event_indicators(WacInstance *inst, const char *call, size_t ni);
WacStatus wac_get_continuous_states(WacInstance *inst, const char *call, double x[], size_t nx);
WacStatus wac_get_nominals(WacInstance *inst, const char *call, double nominals[], size_t nx);

#endif
