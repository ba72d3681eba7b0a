/* The shared FMI 2.0 layer of the native WAcrobot FMUs (Model Exchange and Co-Simulation).
 *
 * One model (model_api.h) becomes an FMU here. The layer owns:
 *  - the state machine: ALLOWED[] says in which states each call is legal; a call in any other
 *    state returns fmi2Error with a message naming the call and the state, and changes nothing;
 *  - the values (indexed by value reference), validated on every set;
 *  - logging: every warning/error goes to the host's logger whether or not debug logging is on
 *    (fmi2SetDebugLogging only adds the informational messages);
 *  - the FMU state: one serialisation format (magic, version, GUID, sizes, then the values, the
 *    layer state and the model's data block) used by get/set and serialize/deserialize, so a
 *    restored state is validated the same way whichever path it came through.
 * Written in the spirit of modelica/Reference-FMUs (state masks per call), not copied from it.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model_api.h"

/* -- the state machine ---------------------------------------------------------------------- */
typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,     /* CS: slave initialised, ready for doStep */
    ST_EVENT = 1 << 3,             /* ME event mode */
    ST_CONTINUOUS = 1 << 4,        /* ME continuous-time mode */
    ST_TERMINATED = 1 << 5,
    ST_ERROR = 1 << 6              /* after a failed initialisation: reset, free, get, set state */
} LayerState;

#define ST_ANY (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_EVENT | \
                ST_CONTINUOUS | ST_TERMINATED | ST_ERROR)
#define ST_RUNNING (ST_STEP_COMPLETE | ST_EVENT | ST_CONTINUOUS)
#define ST_READABLE (ST_INITIALIZATION | ST_RUNNING | ST_TERMINATED | ST_ERROR)

typedef enum {
    F_SetDebugLogging, F_SetupExperiment, F_EnterInitializationMode, F_ExitInitializationMode,
    F_Terminate, F_Reset, F_GetReal, F_GetInteger, F_GetBoolean, F_GetString, F_SetReal,
    F_SetInteger, F_SetBoolean, F_SetString, F_GetFMUstate, F_SetFMUstate, F_FreeFMUstate,
    F_SerializedFMUstateSize, F_SerializeFMUstate, F_DeSerializeFMUstate,
    F_GetDirectionalDerivative,
    /* CS */
    F_SetRealInputDerivatives, F_GetRealOutputDerivatives, F_DoStep, F_CancelStep, F_GetStatus,
    /* ME */
    F_EnterEventMode, F_NewDiscreteStates, F_EnterContinuousTimeMode, F_CompletedIntegratorStep,
    F_SetTime, F_SetContinuousStates, F_GetDerivatives, F_GetEventIndicators,
    F_GetContinuousStates, F_GetNominalsOfContinuousStates,
    F_COUNT
} Call;

typedef struct {
    const char *name;
    unsigned states;       /* LayerState mask where the call is allowed */
    int interface;         /* 0 = both, 1 = CS only, 2 = ME only */
} CallRule;

/* Which call is allowed in which state (FMI 2.0 standard, sections 3.2.3 and 4.2.4). */
static const CallRule ALLOWED[F_COUNT] = {
    [F_SetDebugLogging] = {"fmi2SetDebugLogging", ST_ANY, 0},
    [F_SetupExperiment] = {"fmi2SetupExperiment", ST_INSTANTIATED, 0},
    [F_EnterInitializationMode] = {"fmi2EnterInitializationMode", ST_INSTANTIATED, 0},
    [F_ExitInitializationMode] = {"fmi2ExitInitializationMode", ST_INITIALIZATION, 0},
    [F_Terminate] = {"fmi2Terminate", ST_RUNNING, 0},
    [F_Reset] = {"fmi2Reset", ST_ANY, 0},
    [F_GetReal] = {"fmi2GetReal", ST_READABLE, 0},
    [F_GetInteger] = {"fmi2GetInteger", ST_READABLE, 0},
    [F_GetBoolean] = {"fmi2GetBoolean", ST_READABLE, 0},
    [F_GetString] = {"fmi2GetString", ST_READABLE, 0},
    [F_SetReal] = {"fmi2SetReal", ST_INSTANTIATED | ST_INITIALIZATION | ST_RUNNING, 0},
    [F_SetInteger] = {"fmi2SetInteger", ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE |
                      ST_EVENT, 0},
    [F_SetBoolean] = {"fmi2SetBoolean", ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE |
                      ST_EVENT, 0},
    [F_SetString] = {"fmi2SetString", ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE |
                     ST_EVENT, 0},
    [F_GetFMUstate] = {"fmi2GetFMUstate", ST_ANY, 0},
    [F_SetFMUstate] = {"fmi2SetFMUstate", ST_ANY, 0},
    [F_FreeFMUstate] = {"fmi2FreeFMUstate", ST_ANY, 0},
    [F_SerializedFMUstateSize] = {"fmi2SerializedFMUstateSize", ST_ANY, 0},
    [F_SerializeFMUstate] = {"fmi2SerializeFMUstate", ST_ANY, 0},
    [F_DeSerializeFMUstate] = {"fmi2DeSerializeFMUstate", ST_ANY, 0},
    [F_GetDirectionalDerivative] = {"fmi2GetDirectionalDerivative", ST_READABLE, 0},
    [F_SetRealInputDerivatives] = {"fmi2SetRealInputDerivatives",
                                   ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE, 1},
    [F_GetRealOutputDerivatives] = {"fmi2GetRealOutputDerivatives",
                                    ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR, 1},
    [F_DoStep] = {"fmi2DoStep", ST_STEP_COMPLETE, 1},
    [F_CancelStep] = {"fmi2CancelStep", ST_STEP_COMPLETE, 1},
    [F_GetStatus] = {"fmi2GetStatus", ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR, 1},
    [F_EnterEventMode] = {"fmi2EnterEventMode", ST_EVENT | ST_CONTINUOUS, 2},
    [F_NewDiscreteStates] = {"fmi2NewDiscreteStates", ST_EVENT, 2},
    [F_EnterContinuousTimeMode] = {"fmi2EnterContinuousTimeMode", ST_EVENT, 2},
    [F_CompletedIntegratorStep] = {"fmi2CompletedIntegratorStep", ST_CONTINUOUS, 2},
    [F_SetTime] = {"fmi2SetTime", ST_EVENT | ST_CONTINUOUS, 2},
    [F_SetContinuousStates] = {"fmi2SetContinuousStates", ST_CONTINUOUS, 2},
    [F_GetDerivatives] = {"fmi2GetDerivatives", ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS |
                          ST_TERMINATED | ST_ERROR, 2},
    [F_GetEventIndicators] = {"fmi2GetEventIndicators", ST_INITIALIZATION | ST_EVENT |
                              ST_CONTINUOUS | ST_TERMINATED | ST_ERROR, 2},
    [F_GetContinuousStates] = {"fmi2GetContinuousStates", ST_INITIALIZATION | ST_EVENT |
                               ST_CONTINUOUS | ST_TERMINATED | ST_ERROR, 2},
    [F_GetNominalsOfContinuousStates] = {"fmi2GetNominalsOfContinuousStates",
                                         ST_INSTANTIATED | ST_EVENT | ST_CONTINUOUS |
                                         ST_TERMINATED | ST_ERROR, 2},
};

static const char *state_name(unsigned state)
{
    switch (state) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INITIALIZATION: return "initialization mode";
    case ST_STEP_COMPLETE: return "step mode (initialised)";
    case ST_EVENT: return "event mode";
    case ST_CONTINUOUS: return "continuous-time mode";
    case ST_TERMINATED: return "terminated";
    case ST_ERROR: return "error (after a failed call; only get, reset, free allowed)";
    default: return "unknown";
    }
}

/* -- the instance --------------------------------------------------------------------------- */
#define INSTANCE_MAGIC 0x57414349u   /* 'WACI': guards against foreign or freed pointers */
#define STATE_MAGIC 0x57414353u      /* 'WACS': a serialised FMU state */
#define STATE_VERSION 1u
#define GUID_FIELD 64
#define MAX_INPUT_FAULTS 8

struct WacInstance {
    uint32_t magic;
    fmi2CallbackFunctions callbacks;
    char *name;
    char *resource_dir;           /* decoded path of fmuResourceLocation ("" if none) */
    fmi2Type type;
    int logging_on;
    unsigned state;
    double time;
    double start_time;
    int stop_time_defined;        /* fmi2SetupExperiment: a doStep past stop_time is an error */
    double stop_time;
    int initialized;
    int outputs_stale;            /* initialisation mode: outputs need initial_outputs() */
    int me_dirty;                 /* ME: outputs need update_outputs() */
    int input_fault;              /* vr + 1 of a refused (non-finite) input, 0 = none */
    double *real;
    int *integer;
    void *data;
    void *cache;
};

/* The part of an instance an FMU state saves, in this order after the header. */
typedef struct {
    uint32_t magic, version;
    char guid[GUID_FIELD];
    uint64_t total_size, n_variables, data_size;
    uint32_t state;
    int32_t initialized, input_fault, reserved;
    double time, start_time;
} StateHeader;

static size_t state_size(void)
{
    return sizeof(StateHeader) + wac_model.n_variables * (sizeof(double) + sizeof(int32_t))
           + wac_model.data_size;
}

/* -- model-side accessors -------------------------------------------------------------------- */
double *wac_real(WacInstance *inst) { return inst->real; }
int *wac_int(WacInstance *inst) { return inst->integer; }
void *wac_data(WacInstance *inst) { return inst->data; }
void **wac_cache(WacInstance *inst) { return &inst->cache; }
const char *wac_instance_name(const WacInstance *inst) { return inst->name; }
double wac_start_time(const WacInstance *inst) { return inst->start_time; }
int wac_is_initialized(const WacInstance *inst) { return inst->initialized; }
const char *wac_resource_dir(const WacInstance *inst) { return inst->resource_dir; }

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* file:///a/b%20c/ or file:/a/b/ or file://localhost/a/ -> /a/b c (malloc'd; "" otherwise). */
static char *resource_path(const char *uri)
{
    const char *p = NULL;
    if (uri && strncmp(uri, "file://localhost/", 17) == 0)
        p = uri + 16;
    else if (uri && strncmp(uri, "file:///", 8) == 0)
        p = uri + 7;
    else if (uri && strncmp(uri, "file:/", 6) == 0)
        p = uri + 5;
    char *out = malloc((p ? strlen(p) : 0) + 1);
    if (!out)
        return NULL;
    size_t j = 0;
    for (; p && *p; p++) {
        int hi, lo;
        if (*p == '%' && (hi = hex_digit(p[1])) >= 0 && (lo = hex_digit(p[2])) >= 0) {
            out[j++] = (char)(hi * 16 + lo);
            p += 2;
        } else {
            out[j++] = *p;
        }
    }
    while (j > 1 && out[j - 1] == '/')
        j--;
    out[j] = '\0';
    return out;
}

static fmi2Status to_fmi(WacStatus s)
{
    switch (s) {
    case WAC_OK: return fmi2OK;
    case WAC_WARNING: return fmi2Warning;
    case WAC_DISCARD: return fmi2Discard;
    default: return fmi2Error;
    }
}

static void vlog(WacInstance *inst, fmi2Status status, const char *format, va_list args)
{
    char text[1024], escaped[2048];
    static const char *categories[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                       "logStatusError", "logStatusFatal", "logAll"};
    if (!inst || !inst->callbacks.logger)
        return;
    if (status == fmi2OK && !inst->logging_on)
        return;   /* errors and warnings always reach the host */
    vsnprintf(text, sizeof text, format, args);
    /* The host's logger treats the message as a printf format: double every '%'. */
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < sizeof escaped; i++) {
        if (text[i] == '%')
            escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    inst->callbacks.logger(inst->callbacks.componentEnvironment, inst->name, status,
                           categories[status <= fmi2Pending ? status : 0], escaped);
}

void wac_log(WacInstance *inst, WacStatus status, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vlog(inst, to_fmi(status), format, args);
    va_end(args);
}

static void layer_log(WacInstance *inst, fmi2Status status, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
static void layer_log(WacInstance *inst, fmi2Status status, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vlog(inst, status, format, args);
    va_end(args);
}

/* A valid instance pointer of ours, allowed to make `call` now? Logs and returns 0 if not. */
static int allowed(WacInstance *inst, Call call)
{
    const CallRule *rule = &ALLOWED[call];
    if (!inst || inst->magic != INSTANCE_MAGIC)
        return 0;
    if (rule->interface == 1 && inst->type != fmi2CoSimulation) {
        layer_log(inst, fmi2Error, "%s: a Co-Simulation call on a Model Exchange instance",
                  rule->name);
        return 0;
    }
    if (rule->interface == 2 && inst->type != fmi2ModelExchange) {
        layer_log(inst, fmi2Error, "%s: a Model Exchange call on a Co-Simulation instance",
                  rule->name);
        return 0;
    }
    if (!(rule->states & inst->state)) {
        layer_log(inst, fmi2Error, "%s is not allowed in state %s", rule->name,
                  state_name(inst->state));
        return 0;
    }
    return 1;
}

static int check_vrs(WacInstance *inst, const char *call, const fmi2ValueReference vr[],
                     size_t nvr, WacType type)
{
    static const char *type_names[] = {"Real", "Integer", "Boolean"};
    if (nvr > 0 && !vr) {
        layer_log(inst, fmi2Error, "%s: value-reference array is NULL", call);
        return 0;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= wac_model.n_variables) {
            layer_log(inst, fmi2Error, "%s: unknown value reference %u (the model has %u "
                      "variables)", call, (unsigned)vr[i], wac_model.n_variables);
            return 0;
        }
        if (wac_model.variables[vr[i]].type != type) {
            layer_log(inst, fmi2Error, "%s: %s is not a %s", call,
                      wac_model.variables[vr[i]].name, type_names[type]);
            return 0;
        }
    }
    return 1;
}

/* May the host set variable `vr` now? Logs and returns 0 if not. */
static int settable(WacInstance *inst, const char *call, fmi2ValueReference vr)
{
    const WacVariable *var = &wac_model.variables[vr];
    if (var->causality == WAC_OUTPUT || var->causality == WAC_LOCAL) {
        layer_log(inst, fmi2Error, "%s: %s is an %s and cannot be set", call, var->name,
                  var->causality == WAC_OUTPUT ? "output" : "internal variable");
        return 0;
    }
    if (var->causality == WAC_PARAMETER && var->variability == WAC_FIXED &&
        !(inst->state & (ST_INSTANTIATED | ST_INITIALIZATION))) {
        layer_log(inst, fmi2Error, "%s: %s is a fixed parameter and cannot change after "
                  "initialisation", call, var->name);
        return 0;
    }
    if (inst->state == ST_CONTINUOUS && var->causality != WAC_INPUT) {
        layer_log(inst, fmi2Error, "%s: only inputs may be set in continuous-time mode (%s)",
                  call, var->name);
        return 0;
    }
    return 1;
}

static void reset_values(WacInstance *inst)
{
    for (unsigned i = 0; i < wac_model.n_variables; i++) {
        const WacVariable *var = &wac_model.variables[i];
        if (var->type == WAC_REAL)
            inst->real[i] = var->start;
        else
            inst->integer[i] = (int)var->start;
    }
    if (wac_model.data_size)
        memset(inst->data, 0, wac_model.data_size);
    if (inst->cache && wac_model.free_cache)
        wac_model.free_cache(inst);
    inst->cache = NULL;
    inst->state = ST_INSTANTIATED;
    inst->time = inst->start_time = 0.0;
    inst->stop_time_defined = 0;
    inst->stop_time = 0.0;
    inst->initialized = 0;
    inst->outputs_stale = 1;
    inst->me_dirty = 1;
    inst->input_fault = 0;
}

/* -- inquire, instantiate, free -------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)visible;
    WacInstance probe;   /* logs through the host's logger before anything is allocated */
    memset(&probe, 0, sizeof probe);
    if (functions)
        probe.callbacks = *functions;
    probe.name = (char *)(instanceName ? instanceName : "?");
    if (!instanceName || !instanceName[0]) {
        layer_log(&probe, fmi2Error, "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, wac_model.guid) != 0) {
        layer_log(&probe, fmi2Error, "fmi2Instantiate: GUID %s does not match this binary's "
                  "%s (model description and binary of different builds)",
                  fmuGUID ? fmuGUID : "(null)", wac_model.guid);
        return NULL;
    }
    if ((fmuType == fmi2CoSimulation && !wac_model.has_cs) ||
        (fmuType == fmi2ModelExchange && !wac_model.has_me) ||
        (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange)) {
        layer_log(&probe, fmi2Error, "fmi2Instantiate: %s does not support %s",
                  wac_model.model_identifier,
                  fmuType == fmi2ModelExchange ? "Model Exchange" : "this interface type");
        return NULL;
    }
    WacInstance *inst = calloc(1, sizeof *inst);
    if (!inst) {
        layer_log(&probe, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    inst->callbacks = probe.callbacks;
    inst->name = malloc(strlen(instanceName) + 1);
    inst->resource_dir = resource_path(fmuResourceLocation);
    inst->real = calloc(wac_model.n_variables ? wac_model.n_variables : 1, sizeof(double));
    inst->integer = calloc(wac_model.n_variables ? wac_model.n_variables : 1, sizeof(int));
    inst->data = calloc(wac_model.data_size ? wac_model.data_size : 1, 1);
    if (!inst->name || !inst->resource_dir || !inst->real || !inst->integer || !inst->data) {
        free(inst->name);
        free(inst->resource_dir);
        free(inst->real);
        free(inst->integer);
        free(inst->data);
        free(inst);
        layer_log(&probe, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    strcpy(inst->name, instanceName);
    inst->magic = INSTANCE_MAGIC;
    inst->type = fmuType;
    inst->logging_on = loggingOn ? 1 : 0;
    reset_values(inst);
    return inst;
}

void fmi2FreeInstance(fmi2Component c)
{
    WacInstance *inst = c;
    if (!inst || inst->magic != INSTANCE_MAGIC)
        return;
    if (inst->cache && wac_model.free_cache)
        wac_model.free_cache(inst);
    inst->magic = 0;
    free(inst->name);
    free(inst->resource_dir);
    free(inst->real);
    free(inst->integer);
    free(inst->data);
    free(inst);
}

/* The <LogCategories> of every native model description (the pythonfmu ones'). */
static const char *const LOG_CATEGORIES[] = {"logStatusWarning", "logStatusDiscard",
                                             "logStatusError", "logStatusFatal", "logAll"};

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    WacInstance *inst = c;
    if (!allowed(inst, F_SetDebugLogging))
        return fmi2Error;
    /* FMI 2.0 (2.1.5): the categories are those of <LogCategories>; refuse any other name
     * (as the Reference FMUs do) instead of silently switching everything. */
    if (nCategories > 0 && !categories) {
        layer_log(inst, fmi2Error, "fmi2SetDebugLogging: %lu categories but a NULL array",
                  (unsigned long)nCategories);
        return fmi2Error;
    }
    for (size_t i = 0; i < nCategories; i++) {
        size_t k = 0;
        while (k < sizeof LOG_CATEGORIES / sizeof *LOG_CATEGORIES &&
               (!categories[i] || strcmp(categories[i], LOG_CATEGORIES[k]) != 0))
            k++;
        if (k == sizeof LOG_CATEGORIES / sizeof *LOG_CATEGORIES) {
            layer_log(inst, fmi2Error, "fmi2SetDebugLogging: unknown log category \"%s\" (the "
                      "model description declares logStatusWarning, logStatusDiscard, "
                      "logStatusError, logStatusFatal, logAll); logging unchanged",
                      categories[i] ? categories[i] : "(null)");
            return fmi2Error;
        }
    }
    /* Errors and warnings always reach the logger; the flag only adds the informational
     * messages, which belong to logAll. */
    inst->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* -- initialisation, termination, reset ------------------------------------------------------ */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    WacInstance *inst = c;
    if (!allowed(inst, F_SetupExperiment))
        return fmi2Error;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        layer_log(inst, fmi2Error, "fmi2SetupExperiment: start time %g s / stop time %g s "
                  "refused (finite, stop >= start)", startTime, stopTime);
        return fmi2Error;
    }
    inst->start_time = inst->time = startTime;
    inst->stop_time_defined = stopTimeDefined ? 1 : 0;
    inst->stop_time = stopTimeDefined ? stopTime : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_EnterInitializationMode))
        return fmi2Error;
    inst->state = ST_INITIALIZATION;
    inst->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_ExitInitializationMode))
        return fmi2Error;
    for (unsigned i = 0; i < wac_model.n_variables; i++) {
        if (wac_model.variables[i].type == WAC_REAL && !isfinite(inst->real[i])) {
            layer_log(inst, fmi2Error, "%s: invalid parameters: %s = %g is not finite",
                      inst->name, wac_model.variables[i].name, inst->real[i]);
            inst->state = ST_ERROR;
            return fmi2Error;
        }
    }
    if (inst->input_fault) {
        layer_log(inst, fmi2Error, "%s: initialisation refused: input %s was set to a "
                  "non-finite value (refused) and has not been set again",
                  inst->name, wac_model.variables[inst->input_fault - 1].name);
        inst->state = ST_ERROR;
        return fmi2Error;
    }
    WacStatus s = wac_model.initialize(inst);
    if (s >= WAC_DISCARD) {
        inst->state = ST_ERROR;
        return fmi2Error;
    }
    inst->initialized = 1;
    inst->me_dirty = 1;
    inst->time = inst->start_time;
    inst->state = inst->type == fmi2CoSimulation ? ST_STEP_COMPLETE : ST_EVENT;
    return to_fmi(s);
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_Terminate))
        return fmi2Error;
    inst->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_Reset))
        return fmi2Error;
    reset_values(inst);
    return fmi2OK;
}

/* -- get and set ------------------------------------------------------------------------------- */
static void refresh_outputs(WacInstance *inst)
{
    if (inst->state == ST_INITIALIZATION) {
        if (inst->outputs_stale && wac_model.initial_outputs) {
            inst->outputs_stale = 0;
            if (wac_model.initial_outputs(inst) != WAC_OK)
                layer_log(inst, fmi2Warning, "initial outputs not available yet (parameters "
                          "being set?); the verdict comes at fmi2ExitInitializationMode");
        }
    } else if (inst->type == fmi2ModelExchange && inst->initialized && inst->me_dirty &&
               wac_model.update_outputs) {
        inst->me_dirty = 0;
        wac_model.update_outputs(inst);
    }
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    WacInstance *inst = c;
    if (!allowed(inst, F_GetReal) || !check_vrs(inst, "fmi2GetReal", vr, nvr, WAC_REAL))
        return fmi2Error;
    if (nvr && !value)
        return fmi2Error;
    refresh_outputs(inst);
    for (size_t i = 0; i < nvr; i++)
        value[i] = inst->real[vr[i]];
    return fmi2OK;
}

static fmi2Status get_ints(WacInstance *inst, Call call, const fmi2ValueReference vr[],
                           size_t nvr, int value[], WacType type)
{
    if (!allowed(inst, call) || !check_vrs(inst, ALLOWED[call].name, vr, nvr, type))
        return fmi2Error;
    if (nvr && !value)
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        value[i] = inst->integer[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    return get_ints(c, F_GetInteger, vr, nvr, value, WAC_INTEGER);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    return get_ints(c, F_GetBoolean, vr, nvr, value, WAC_BOOLEAN);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    (void)vr;
    (void)value;
    WacInstance *inst = c;
    if (!allowed(inst, F_GetString))
        return fmi2Error;
    if (nvr) {
        layer_log(inst, fmi2Error, "fmi2GetString: %s has no String variables",
                  wac_model.model_identifier);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    WacInstance *inst = c;
    fmi2Status status = fmi2OK;
    if (!allowed(inst, F_SetReal) || !check_vrs(inst, "fmi2SetReal", vr, nvr, WAC_REAL))
        return fmi2Error;
    if (nvr && !value)
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        const WacVariable *var = &wac_model.variables[vr[i]];
        if (!settable(inst, "fmi2SetReal", vr[i])) {
            status = fmi2Error;
            continue;
        }
        if (!isfinite(value[i])) {
            layer_log(inst, fmi2Error, "%s = %g is not finite; value refused, kept %.17g",
                      var->name, value[i], inst->real[vr[i]]);
            if (var->causality == WAC_INPUT)
                inst->input_fault = (int)vr[i] + 1;   /* the next doStep is refused */
            status = fmi2Error;
            continue;
        }
        if (inst->input_fault == (int)vr[i] + 1)
            inst->input_fault = 0;
        inst->real[vr[i]] = value[i];
    }
    inst->outputs_stale = 1;
    inst->me_dirty = 1;
    return status;
}

static fmi2Status set_ints(WacInstance *inst, Call call, const fmi2ValueReference vr[],
                           size_t nvr, const int value[], WacType type)
{
    fmi2Status status = fmi2OK;
    if (!allowed(inst, call) || !check_vrs(inst, ALLOWED[call].name, vr, nvr, type))
        return fmi2Error;
    if (nvr && !value)
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (!settable(inst, ALLOWED[call].name, vr[i])) {
            status = fmi2Error;
            continue;
        }
        inst->integer[vr[i]] = type == WAC_BOOLEAN ? (value[i] != 0) : value[i];
    }
    inst->outputs_stale = 1;
    inst->me_dirty = 1;
    return status;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    return set_ints(c, F_SetInteger, vr, nvr, value, WAC_INTEGER);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    return set_ints(c, F_SetBoolean, vr, nvr, value, WAC_BOOLEAN);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr;
    (void)value;
    WacInstance *inst = c;
    if (!allowed(inst, F_SetString))
        return fmi2Error;
    if (nvr) {
        layer_log(inst, fmi2Error, "fmi2SetString: %s has no String variables",
                  wac_model.model_identifier);
        return fmi2Error;
    }
    return fmi2OK;
}

/* -- FMU state --------------------------------------------------------------------------------- */
static void serialize(const WacInstance *inst, unsigned char *out)
{
    StateHeader h;
    memset(&h, 0, sizeof h);
    h.magic = STATE_MAGIC;
    h.version = STATE_VERSION;
    strncpy(h.guid, wac_model.guid, GUID_FIELD - 1);
    h.total_size = state_size();
    h.n_variables = wac_model.n_variables;
    h.data_size = wac_model.data_size;
    h.state = inst->state;
    h.initialized = inst->initialized;
    h.input_fault = inst->input_fault;
    h.time = inst->time;
    h.start_time = inst->start_time;
    memcpy(out, &h, sizeof h);
    out += sizeof h;
    memcpy(out, inst->real, wac_model.n_variables * sizeof(double));
    out += wac_model.n_variables * sizeof(double);
    for (unsigned i = 0; i < wac_model.n_variables; i++) {
        int32_t v = inst->integer[i];
        memcpy(out, &v, sizeof v);
        out += sizeof v;
    }
    if (wac_model.data_size)
        memcpy(out, inst->data, wac_model.data_size);
}

/* Validate a serialised state of `size` bytes; log why not and return 0 if it is not ours. */
static int valid_state(WacInstance *inst, const char *call, const unsigned char *in, size_t size)
{
    StateHeader h;
    if (!in || size < sizeof h) {
        layer_log(inst, fmi2Error, "%s: FMU state of %lu bytes refused: too short (%lu "
                  "expected)", call, (unsigned long)size, (unsigned long)state_size());
        return 0;
    }
    memcpy(&h, in, sizeof h);
    if (h.magic != STATE_MAGIC || h.version != STATE_VERSION) {
        layer_log(inst, fmi2Error, "%s: not a %s FMU state (bad magic or version)", call,
                  wac_model.model_identifier);
        return 0;
    }
    if (strncmp(h.guid, wac_model.guid, GUID_FIELD) != 0) {
        layer_log(inst, fmi2Error, "%s: FMU state of another model (GUID %.64s, this is %s)",
                  call, h.guid, wac_model.guid);
        return 0;
    }
    if (h.total_size != size || size != state_size() || h.n_variables != wac_model.n_variables
        || h.data_size != wac_model.data_size) {
        layer_log(inst, fmi2Error, "%s: FMU state size %lu does not match this model's %lu",
                  call, (unsigned long)size, (unsigned long)state_size());
        return 0;
    }
    {
        const unsigned char *values = in + sizeof h;
        for (unsigned i = 0; i < wac_model.n_variables; i++) {
            double v;
            int32_t k;
            memcpy(&v, values + i * sizeof(double), sizeof v);
            memcpy(&k, values + wac_model.n_variables * sizeof(double) + i * sizeof k, sizeof k);
            const WacVariable *var = &wac_model.variables[i];
            if ((var->type == WAC_REAL && !isfinite(v)) ||
                (var->type == WAC_BOOLEAN && k != 0 && k != 1)) {
                layer_log(inst, fmi2Error, "%s: FMU state refused: %s holds an invalid value",
                          call, var->name);
                return 0;
            }
        }
    }
    if (h.input_fault < 0 || h.input_fault > (int32_t)wac_model.n_variables ||
        (h.input_fault > 0 && wac_model.variables[h.input_fault - 1].causality != WAC_INPUT) ||
        (h.initialized != 0 && h.initialized != 1) || !isfinite(h.time) ||
        !isfinite(h.start_time) || h.reserved != 0) {
        layer_log(inst, fmi2Error, "%s: FMU state refused: malformed bookkeeping", call);
        return 0;
    }
    /* Running or terminated means initialised; before initialisation it cannot be. A state
     * claiming otherwise would step a model whose data block was never set up. */
    if (((h.state & (ST_RUNNING | ST_TERMINATED)) && !h.initialized) ||
        ((h.state & (ST_INSTANTIATED | ST_INITIALIZATION)) && h.initialized)) {
        layer_log(inst, fmi2Error, "%s: FMU state refused: machine state %s with initialised "
                  "= %d is inconsistent", call, state_name(h.state), (int)h.initialized);
        return 0;
    }
    switch (h.state) {
    case ST_INSTANTIATED: case ST_INITIALIZATION: case ST_TERMINATED: case ST_ERROR:
        break;
    case ST_STEP_COMPLETE:
        if (inst->type != fmi2CoSimulation)
            goto wrong_type;
        break;
    case ST_EVENT: case ST_CONTINUOUS:
        if (inst->type != fmi2ModelExchange)
            goto wrong_type;
        break;
    default:
        layer_log(inst, fmi2Error, "%s: FMU state holds an unknown machine state %u", call,
                  (unsigned)h.state);
        return 0;
    }
    return 1;
wrong_type:
    layer_log(inst, fmi2Error, "%s: FMU state of a %s instance given to a %s instance", call,
              inst->type == fmi2CoSimulation ? "Model Exchange" : "Co-Simulation",
              inst->type == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange");
    return 0;
}

/* Copy a validated state into the instance (no model callback). */
static void apply_state(WacInstance *inst, const unsigned char *in)
{
    StateHeader h;
    memcpy(&h, in, sizeof h);
    in += sizeof h;
    memcpy(inst->real, in, wac_model.n_variables * sizeof(double));
    in += wac_model.n_variables * sizeof(double);
    for (unsigned i = 0; i < wac_model.n_variables; i++) {
        int32_t v;
        memcpy(&v, in, sizeof v);
        inst->integer[i] = v;
        in += sizeof v;
    }
    if (wac_model.data_size)
        memcpy(inst->data, in, wac_model.data_size);
    inst->state = h.state;
    inst->initialized = h.initialized;
    inst->input_fault = h.input_fault;
    inst->time = h.time;
    inst->start_time = h.start_time;
    inst->outputs_stale = 1;
    inst->me_dirty = 1;
}

/* Restore a validated state. If the model refuses it (restored(): invalid parameters, an
 * inconsistent data block), the instance gets its previous state back: a refused
 * fmi2SetFMUstate changes nothing, as documented. */
static fmi2Status restore(WacInstance *inst, const unsigned char *in)
{
    unsigned char *previous = NULL;
    if (wac_model.restored) {
        previous = malloc(state_size());
        if (!previous) {
            layer_log(inst, fmi2Error, "fmi2SetFMUstate: out of memory");
            return fmi2Error;
        }
        serialize(inst, previous);
    }
    apply_state(inst, in);
    if (wac_model.restored && wac_model.restored(inst) >= WAC_DISCARD) {
        apply_state(inst, previous);
        if (wac_model.restored(inst) >= WAC_DISCARD)   /* cannot happen: it was accepted */
            inst->state = ST_ERROR;
        free(previous);
        return fmi2Error;
    }
    free(previous);
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_GetFMUstate))
        return fmi2Error;
    if (!FMUstate) {
        layer_log(inst, fmi2Error, "fmi2GetFMUstate: NULL state pointer");
        return fmi2Error;
    }
    unsigned char *blob = *FMUstate;
    if (blob && !valid_state(inst, "fmi2GetFMUstate (reusing a state)", blob, state_size()))
        return fmi2Error;
    if (!blob) {
        blob = malloc(state_size());
        if (!blob) {
            layer_log(inst, fmi2Error, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
    }
    serialize(inst, blob);
    *FMUstate = blob;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_SetFMUstate))
        return fmi2Error;
    if (!valid_state(inst, "fmi2SetFMUstate", FMUstate, state_size()))
        return fmi2Error;
    return restore(inst, FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_FreeFMUstate))
        return fmi2Error;
    if (FMUstate && *FMUstate) {
        if (!valid_state(inst, "fmi2FreeFMUstate", *FMUstate, state_size()))
            return fmi2Error;
        /* Wipe the magic: a host that keeps using the freed pointer (undefined behaviour)
         * most likely meets "not a ... FMU state" instead of a state that looks valid. */
        memset(*FMUstate, 0, sizeof(StateHeader));
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_SerializedFMUstateSize))
        return fmi2Error;
    if (!size || !valid_state(inst, "fmi2SerializedFMUstateSize", FMUstate, state_size()))
        return fmi2Error;
    *size = state_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_SerializeFMUstate))
        return fmi2Error;
    if (!valid_state(inst, "fmi2SerializeFMUstate", FMUstate, state_size()))
        return fmi2Error;
    if (!serializedState || size < state_size()) {
        layer_log(inst, fmi2Error, "fmi2SerializeFMUstate: buffer of %lu bytes, %lu needed",
                  (unsigned long)size, (unsigned long)state_size());
        return fmi2Error;
    }
    memcpy(serializedState, FMUstate, state_size());
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_DeSerializeFMUstate))
        return fmi2Error;
    if (!FMUstate || !valid_state(inst, "fmi2DeSerializeFMUstate",
                                  (const unsigned char *)serializedState, size))
        return fmi2Error;
    unsigned char *blob = malloc(state_size());
    if (!blob) {
        layer_log(inst, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    memcpy(blob, serializedState, state_size());
    *FMUstate = blob;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    WacInstance *inst = c;
    if (!allowed(inst, F_GetDirectionalDerivative))
        return fmi2Error;
    if (!wac_model.directional_derivative || inst->type != fmi2ModelExchange) {
        layer_log(inst, fmi2Error, "fmi2GetDirectionalDerivative: not provided by %s for %s",
                  wac_model.model_identifier,
                  inst->type == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation");
        return fmi2Error;
    }
    if (!check_vrs(inst, "fmi2GetDirectionalDerivative", vUnknown_ref, nUnknown, WAC_REAL) ||
        !check_vrs(inst, "fmi2GetDirectionalDerivative", vKnown_ref, nKnown, WAC_REAL))
        return fmi2Error;
    if ((nKnown && !dvKnown) || (nUnknown && !dvUnknown))
        return fmi2Error;
    if (!inst->initialized) {
        /* The model's parameters live in its data block only after initialisation: computing
         * here would return NaN with fmi2OK. */
        layer_log(inst, fmi2Error, "fmi2GetDirectionalDerivative: parameters not validated yet "
                  "(call fmi2ExitInitializationMode first)");
        return fmi2Error;
    }
    for (size_t i = 0; i < nKnown; i++) {
        if (!isfinite(dvKnown[i])) {
            layer_log(inst, fmi2Error, "fmi2GetDirectionalDerivative: seed %g of %s is not "
                      "finite", dvKnown[i], wac_model.variables[vKnown_ref[i]].name);
            return fmi2Error;
        }
    }
    return to_fmi(wac_model.directional_derivative(inst, vUnknown_ref, nUnknown, vKnown_ref,
                                                   nKnown, dvKnown, dvUnknown));
}

/* -- Co-Simulation ---------------------------------------------------------------------------- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)order;
    (void)value;
    WacInstance *inst = c;
    if (!allowed(inst, F_SetRealInputDerivatives))
        return fmi2Error;
    if (nvr) {
        layer_log(inst, fmi2Error, "fmi2SetRealInputDerivatives: %s holds its inputs constant "
                  "over a step (canInterpolateInputs = false)", wac_model.model_identifier);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)order;
    (void)value;
    WacInstance *inst = c;
    if (!allowed(inst, F_GetRealOutputDerivatives))
        return fmi2Error;
    if (nvr) {
        layer_log(inst, fmi2Error, "fmi2GetRealOutputDerivatives: not provided "
                  "(maxOutputDerivativeOrder = 0)");
        return fmi2Error;
    }
    return fmi2OK;
}

/* Equal communication times up to rounding (relative 1e-9, absolute 1e-9 s near 0): a master
 * that computes t = t0 + k h and an FMU that adds the steps differ by a few ulps only. */
static int same_time(double a, double b)
{
    const double scale = fmax(1.0, fmax(fabs(a), fabs(b)));
    return fabs(a - b) <= 1e-9 * scale;
}

/* Longest communication step [s] accepted: far beyond any scenario (12 s), short enough that a
 * model's internal substep loop stays bounded (the plant at max_substep = 1 ms: 3.6e6 RK4
 * substeps, well under a second), so a typo in the host cannot hang it. */
#define MAX_COMMUNICATION_STEP 3600.0

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    WacInstance *inst = c;
    if (!allowed(inst, F_DoStep))
        return fmi2Error;
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize)) {
        layer_log(inst, fmi2Error, "fmi2DoStep: communication step %g s refused: it must be "
                  "positive and finite", communicationStepSize);
        return fmi2Discard;
    }
    if (communicationStepSize > MAX_COMMUNICATION_STEP) {
        layer_log(inst, fmi2Error, "fmi2DoStep: communication step %g s refused: longer than "
                  "%g s", communicationStepSize, MAX_COMMUNICATION_STEP);
        return fmi2Discard;
    }
    if (!isfinite(currentCommunicationPoint)) {
        layer_log(inst, fmi2Error, "fmi2DoStep: communication point %g s is not finite",
                  currentCommunicationPoint);
        return fmi2Discard;
    }
    /* FMI 2.0 (4.2.2): the first step starts at startTime, every later one where the last
     * ended; going back needs fmi2SetFMUstate. A gap or overlap would silently shift a
     * time-dependent model (the reference source) against the others: refuse it, as the
     * Reference FMUs do, and change nothing (the host may retry from the right point). */
    if (!same_time(currentCommunicationPoint, inst->time)) {
        layer_log(inst, fmi2Error, "fmi2DoStep: communication point %.17g s is not the FMU's "
                  "time %.17g s (the start time or the end of the last step): gaps, overlaps "
                  "and going back (without fmi2SetFMUstate) are refused",
                  currentCommunicationPoint, inst->time);
        return fmi2Error;
    }
    if (inst->stop_time_defined &&
        currentCommunicationPoint + communicationStepSize > inst->stop_time &&
        !same_time(currentCommunicationPoint + communicationStepSize, inst->stop_time)) {
        layer_log(inst, fmi2Error, "fmi2DoStep: the step from %.17g s by %g s ends past the stop "
                  "time %.17g s given to fmi2SetupExperiment; step refused",
                  currentCommunicationPoint, communicationStepSize, inst->stop_time);
        return fmi2Error;
    }
    if (inst->input_fault) {
        layer_log(inst, fmi2Error, "step refused: input %s was set to a non-finite value "
                  "(refused; the step would use a stale input); set it again",
                  wac_model.variables[inst->input_fault - 1].name);
        return fmi2Discard;
    }
    WacStatus s = wac_model.do_step(inst, currentCommunicationPoint, communicationStepSize);
    if (s <= WAC_WARNING)
        inst->time = currentCommunicationPoint + communicationStepSize;
    return to_fmi(s);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_CancelStep))
        return fmi2Error;
    layer_log(inst, fmi2Error, "fmi2CancelStep: doStep is synchronous here; nothing to cancel");
    return fmi2Error;
}

static fmi2Status no_status(fmi2Component c, const char *what)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_GetStatus))
        return fmi2Error;
    layer_log(inst, fmi2Discard, "%s: no asynchronous step, no status to report", what);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    WacInstance *inst = c;
    if (s == fmi2LastSuccessfulTime && value && allowed(inst, F_GetStatus)) {
        *value = inst->time;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetRealStatus");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    WacInstance *inst = c;
    if (s == fmi2Terminated && value && allowed(inst, F_GetStatus)) {
        *value = fmi2False;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetStringStatus");
}

/* -- Model Exchange ---------------------------------------------------------------------------- */
fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_EnterEventMode))
        return fmi2Error;
    inst->state = ST_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_NewDiscreteStates))
        return fmi2Error;
    if (info) {
        info->newDiscreteStatesNeeded = fmi2False;
        info->terminateSimulation = fmi2False;
        info->nominalsOfContinuousStatesChanged = fmi2False;
        info->valuesOfContinuousStatesChanged = fmi2False;
        info->nextEventTimeDefined = fmi2False;
        info->nextEventTime = 0.0;
    }
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_EnterContinuousTimeMode))
        return fmi2Error;
    inst->state = ST_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    WacInstance *inst = c;
    if (!allowed(inst, F_CompletedIntegratorStep))
        return fmi2Error;
    if (enterEventMode)
        *enterEventMode = fmi2False;
    if (terminateSimulation)
        *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_SetTime))
        return fmi2Error;
    if (!isfinite(time)) {
        layer_log(inst, fmi2Error, "fmi2SetTime: time %g s is not finite", time);
        return fmi2Error;
    }
    inst->time = time;
    inst->me_dirty = 1;
    return fmi2OK;
}

static int check_state_count(WacInstance *inst, const char *call, size_t n, const void *array)
{
    if (n != wac_model.n_states || (n && !array)) {
        layer_log(inst, fmi2Error, "%s: %lu states given, the model has %u", call,
                  (unsigned long)n, wac_model.n_states);
        return 0;
    }
    return 1;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_SetContinuousStates) ||
        !check_state_count(inst, "fmi2SetContinuousStates", nx, x))
        return fmi2Error;
    for (size_t i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            layer_log(inst, fmi2Error, "fmi2SetContinuousStates: state %lu = %g is not "
                      "finite; states refused", (unsigned long)i, x[i]);
            return fmi2Error;
        }
    }
    wac_model.set_states(inst, x);
    inst->me_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_GetDerivatives) ||
        !check_state_count(inst, "fmi2GetDerivatives", nx, derivatives))
        return fmi2Error;
    if (!inst->initialized) {
        layer_log(inst, fmi2Error, "fmi2GetDerivatives: parameters not validated yet (call "
                  "fmi2ExitInitializationMode first)");
        return fmi2Error;
    }
    return to_fmi(wac_model.derivatives(inst, inst->time, derivatives));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators;
    WacInstance *inst = c;
    if (!allowed(inst, F_GetEventIndicators))
        return fmi2Error;
    if (ni != wac_model.n_event_indicators) {
        layer_log(inst, fmi2Error, "fmi2GetEventIndicators: %lu indicators asked, the model "
                  "has %u", (unsigned long)ni, wac_model.n_event_indicators);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_GetContinuousStates) ||
        !check_state_count(inst, "fmi2GetContinuousStates", nx, x))
        return fmi2Error;
    if (!inst->initialized && inst->state == ST_INITIALIZATION && wac_model.initial_outputs)
        refresh_outputs(inst);   /* initial states follow the *_start parameters */
    wac_model.get_states(inst, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    WacInstance *inst = c;
    if (!allowed(inst, F_GetNominalsOfContinuousStates) ||
        !check_state_count(inst, "fmi2GetNominalsOfContinuousStates", nx, x_nominal))
        return fmi2Error;
    for (size_t i = 0; i < nx; i++)
        x_nominal[i] = 1.0;
    return fmi2OK;
}
