/* The shared, version-neutral FMI layer of the native WAcrobot FMUs: the instance core.
 *
 * One model (model_api.h) becomes an FMU here and through one thin shim per FMI version
 * (fmi2/fmi2_functions.c, fmi3/fmi3_functions.c; wac_layer.h is the interface between them).
 * The core owns:
 *  - the instance and its state machine state (a shim's table says which call is allowed in
 *    which state; wac_allowed() checks it, logs a refusal naming the call and the state, and
 *    the call then changes nothing);
 *  - the values (indexed by value reference), validated on every set;
 *  - logging: every warning/error goes to the host's logger whether or not debug logging is on
 *    (SetDebugLogging only adds the informational messages);
 *  - the FMU state: one serialisation format (magic, version, GUID, sizes, then the values, the
 *    layer state and the model's data block) used by get/set and serialize/deserialize, so a
 *    restored state is validated the same way whichever path it came through;
 *  - Co-Simulation stepping (time keeping, the step checks) and the Model Exchange state calls.
 * Written in the spirit of modelica/Reference-FMUs (cosimulation.c and state masks per call),
 * not copied from it.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model_api.h"
#include "wac_layer.h"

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

struct WacInstance {
    uint32_t magic;
    const WacApi *api;            /* the FMI version this instance was made by */
    void (*logger)(void);         /* the host's logger, of the api's signature */
    void *environment;            /* the host's component / instance environment */
    char *name;
    char *resource_dir;           /* file-system path of the resources folder ("" if none) */
    WacInterface type;
    int logging_on;
    unsigned state;
    double time;
    double start_time;
    int stop_time_defined;        /* SetupExperiment: a doStep past stop_time is an error */
    double stop_time;
    int initialized;
    int outputs_stale;            /* initialisation mode: outputs need initial_outputs() */
    int me_dirty;                 /* ME, CS feedthrough: outputs need update_outputs() */
    int input_fault;              /* vr + 1 of a refused (non-finite) input, 0 = none */
    const char *call;             /* the FMI call a model callback runs in (wac_call_name) */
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
const char *wac_call_name(const WacInstance *inst) { return inst->call ? inst->call : "?"; }

/* -- shim-side accessors --------------------------------------------------------------------- */
int wac_is_instance(const WacInstance *inst) { return inst && inst->magic == INSTANCE_MAGIC; }
WacInterface wac_interface(const WacInstance *inst) { return inst->type; }
unsigned wac_state(const WacInstance *inst) { return inst->state; }
double wac_time(const WacInstance *inst) { return inst->time; }

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

char *wac_resource_path_from_uri(const char *uri)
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

/* A plain path (FMI 3.0 resourcePath), without trailing separators (malloc'd; "" if NULL). */
static char *plain_path(const char *path)
{
    size_t n = path ? strlen(path) : 0;
    char *out = malloc(n + 1);
    if (!out)
        return NULL;
    if (n)
        memcpy(out, path, n);
    while (n > 1 && (out[n - 1] == '/' || out[n - 1] == '\\'))
        n--;
    out[n] = '\0';
    return out;
}

static void vlog(WacInstance *inst, WacStatus status, const char *format, va_list args)
{
    char text[1024];
    static const char *categories[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                       "logStatusError", "logStatusFatal", "logAll"};
    if (!inst || !inst->logger || !inst->api)
        return;
    if (status == WAC_OK && !inst->logging_on)
        return;   /* errors and warnings always reach the host */
    vsnprintf(text, sizeof text, format, args);
    inst->api->emit(inst->logger, inst->environment, inst->name, (int)status,
                    categories[(unsigned)status <= 5u ? (unsigned)status : 0u], text);
}

void wac_log(WacInstance *inst, WacStatus status, const char *format, ...)
{
    /* A model message names the host's call it answers (the model never knows it): the
     * core sets inst->call before every model callback. */
    char text[1024];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    if (inst && inst->call)
        wac_layer_log(inst, status, "%s: %s", inst->call, text);
    else
        wac_layer_log(inst, status, "%s", text);
}

void wac_layer_log(WacInstance *inst, WacStatus status, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vlog(inst, status, format, args);
    va_end(args);
}

#define layer_log wac_layer_log

int wac_allowed(WacInstance *inst, const WacCallRule *rule)
{
    if (!inst || inst->magic != INSTANCE_MAGIC)
        return 0;
    if (rule->interface == WAC_CO_SIMULATION && inst->type != WAC_CO_SIMULATION) {
        layer_log(inst, WAC_ERROR, "%s: a Co-Simulation call on a Model Exchange instance",
                  rule->name);
        return 0;
    }
    if (rule->interface == WAC_MODEL_EXCHANGE && inst->type != WAC_MODEL_EXCHANGE) {
        layer_log(inst, WAC_ERROR, "%s: a Model Exchange call on a Co-Simulation instance",
                  rule->name);
        return 0;
    }
    if (!(rule->states & inst->state)) {
        layer_log(inst, WAC_ERROR, "%s is not allowed in state %s", rule->name,
                  state_name(inst->state));
        return 0;
    }
    return 1;
}

static int is_time(const WacInstance *inst, unsigned vr)
{
    return inst->api->has_time_variable && vr == wac_model.n_variables;
}

/* A value array the host passed for nvr values: NULL is allowed for nvr = 0 only. */
static int check_values(WacInstance *inst, const char *call, size_t nvr, const void *values)
{
    if (nvr > 0 && !values) {
        layer_log(inst, WAC_ERROR, "%s: value array is NULL for %lu value references", call,
                  (unsigned long)nvr);
        return 0;
    }
    return 1;
}

static int check_vrs(WacInstance *inst, const char *call, const unsigned vr[], size_t nvr,
                     WacType type)
{
    const char *const *type_names = inst->api->type_names;
    if (nvr > 0 && !vr) {
        layer_log(inst, WAC_ERROR, "%s: value-reference array is NULL for %lu value "
                  "references", call, (unsigned long)nvr);
        return 0;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (is_time(inst, vr[i])) {
            if (type != WAC_REAL) {
                layer_log(inst, WAC_ERROR, "%s: time is not of type %s (it is a %s)", call,
                          type_names[type], type_names[WAC_REAL]);
                return 0;
            }
            continue;
        }
        if (vr[i] >= wac_model.n_variables) {
            layer_log(inst, WAC_ERROR, "%s: unknown value reference %u (the model has %u "
                      "variables)", call, (unsigned)vr[i], wac_model.n_variables);
            return 0;
        }
        if (wac_model.variables[vr[i]].type != type) {
            const WacType actual = wac_model.variables[vr[i]].type;
            layer_log(inst, WAC_ERROR, "%s: %s is not of type %s (it is a%s %s)", call,
                      wac_model.variables[vr[i]].name, type_names[type],
                      type_names[actual][0] == 'I' ? "n" : "", type_names[actual]);
            return 0;
        }
    }
    return 1;
}

/* May the host set variable `vr` now? Logs and returns 0 if not. */
static int settable(WacInstance *inst, const char *call, unsigned vr)
{
    if (is_time(inst, vr)) {
        layer_log(inst, WAC_ERROR, "%s: time is the independent variable and cannot be set "
                  "(it advances with the steps; Model Exchange: SetTime)", call);
        return 0;
    }
    const WacVariable *var = &wac_model.variables[vr];
    if (var->causality == WAC_OUTPUT || var->causality == WAC_LOCAL) {
        layer_log(inst, WAC_ERROR, "%s: %s is an %s and cannot be set", call, var->name,
                  var->causality == WAC_OUTPUT ? "output" : "internal variable");
        return 0;
    }
    if (var->causality == WAC_PARAMETER && var->variability == WAC_FIXED &&
        !(inst->state & (ST_INSTANTIATED | ST_INITIALIZATION))) {
        layer_log(inst, WAC_ERROR, "%s: %s is a fixed parameter and cannot change after "
                  "initialisation", call, var->name);
        return 0;
    }
    if (inst->state == ST_CONTINUOUS && var->causality != WAC_INPUT) {
        layer_log(inst, WAC_ERROR, "%s: only inputs may be set in continuous-time mode (%s)",
                  call, var->name);
        return 0;
    }
    return 1;
}

/* Start values, cleared data, the state machine at its start; the model's cache freed unless
 * keep_cache (a reset of a model whose cache outlives it, see keep_cache_on_reset). */
static void reset_values(WacInstance *inst, int keep_cache)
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
    if (!keep_cache) {
        if (inst->cache && wac_model.free_cache)
            wac_model.free_cache(inst);
        inst->cache = NULL;
    }
    inst->state = ST_INSTANTIATED;
    inst->time = inst->start_time = 0.0;
    inst->stop_time_defined = 0;
    inst->stop_time = 0.0;
    inst->initialized = 0;
    inst->outputs_stale = 1;
    inst->me_dirty = 1;
    inst->input_fault = 0;
}

/* -- instantiate, free ----------------------------------------------------------------------- */
WacInstance *wac_instantiate(const WacApi *api, void (*logger)(void), void *environment,
                             const char *call, const char *instance_name, WacInterface type,
                             const char *token, const char *resource_dir, int logging_on)
{
    WacInstance probe;   /* logs through the host's logger before anything is allocated */
    memset(&probe, 0, sizeof probe);
    probe.api = api;
    probe.logger = logger;
    probe.environment = environment;
    probe.name = (char *)(instance_name ? instance_name : "?");
    if (!instance_name || !instance_name[0]) {
        layer_log(&probe, WAC_ERROR, "%s: missing instance name", call);
        return NULL;
    }
    if (!token || strcmp(token, wac_model.guid) != 0) {
        layer_log(&probe, WAC_ERROR, "%s: %s %s%s%s does not match this binary's "
                  "%s (model description and binary of different builds)", call,
                  api->token_name, token ? "\"" : "", token ? token : "NULL",
                  token ? "\"" : "", wac_model.guid);
        return NULL;
    }
    if ((type == WAC_CO_SIMULATION && !wac_model.has_cs) ||
        (type == WAC_MODEL_EXCHANGE && !wac_model.has_me) ||
        (type != WAC_CO_SIMULATION && type != WAC_MODEL_EXCHANGE)) {
        layer_log(&probe, WAC_ERROR, "%s: %s does not support %s", call,
                  wac_model.model_identifier,
                  type == WAC_MODEL_EXCHANGE ? "Model Exchange" : "this interface type");
        return NULL;
    }
    WacInstance *inst = calloc(1, sizeof *inst);
    if (!inst) {
        layer_log(&probe, WAC_ERROR, "%s: out of memory", call);
        return NULL;
    }
    inst->api = api;
    inst->logger = logger;
    inst->environment = environment;
    inst->name = malloc(strlen(instance_name) + 1);
    inst->resource_dir = plain_path(resource_dir);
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
        layer_log(&probe, WAC_ERROR, "%s: out of memory", call);
        return NULL;
    }
    strcpy(inst->name, instance_name);
    inst->magic = INSTANCE_MAGIC;
    inst->type = type;
    inst->logging_on = logging_on ? 1 : 0;
    inst->cache = NULL;
    reset_values(inst, 0);
    return inst;
}

void wac_free_instance(WacInstance *inst)
{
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

WacStatus wac_set_debug_logging(WacInstance *inst, const char *call, int logging_on,
                                size_t n_categories, const char *const categories[])
{
    /* The categories are those of <LogCategories> (FMI 2.0 2.1.5, FMI 3.0 2.3.1); refuse any
     * other name (as the Reference FMUs do) instead of silently switching everything. */
    if (n_categories > 0 && !categories) {
        layer_log(inst, WAC_ERROR, "%s: %lu categories but a NULL array", call,
                  (unsigned long)n_categories);
        return WAC_ERROR;
    }
    for (size_t i = 0; i < n_categories; i++) {
        size_t k = 0;
        while (k < sizeof LOG_CATEGORIES / sizeof *LOG_CATEGORIES &&
               (!categories[i] || strcmp(categories[i], LOG_CATEGORIES[k]) != 0))
            k++;
        if (k == sizeof LOG_CATEGORIES / sizeof *LOG_CATEGORIES) {
            layer_log(inst, WAC_ERROR, "%s: unknown log category \"%s\" (the "
                      "model description declares logStatusWarning, logStatusDiscard, "
                      "logStatusError, logStatusFatal, logAll); logging unchanged", call,
                      categories[i] ? categories[i] : "(null)");
            return WAC_ERROR;
        }
    }
    /* Errors and warnings always reach the logger; the flag only adds the informational
     * messages, which belong to logAll. */
    inst->logging_on = logging_on ? 1 : 0;
    return WAC_OK;
}

/* -- initialisation, termination, reset ------------------------------------------------------ */
WacStatus wac_setup_experiment(WacInstance *inst, const char *call, double start_time,
                               int stop_time_defined, double stop_time)
{
    if (!isfinite(start_time) || (stop_time_defined && !(stop_time >= start_time))) {
        layer_log(inst, WAC_ERROR, "%s: start time %g s / stop time %g s "
                  "refused (finite, stop >= start)", call, start_time, stop_time);
        return WAC_ERROR;
    }
    inst->start_time = inst->time = start_time;
    inst->stop_time_defined = stop_time_defined ? 1 : 0;
    inst->stop_time = stop_time_defined ? stop_time : 0.0;
    return WAC_OK;
}

WacStatus wac_enter_initialization_mode(WacInstance *inst)
{
    inst->state = ST_INITIALIZATION;
    inst->outputs_stale = 1;
    return WAC_OK;
}

WacStatus wac_exit_initialization_mode(WacInstance *inst)
{
    for (unsigned i = 0; i < wac_model.n_variables; i++) {
        if (wac_model.variables[i].type == WAC_REAL && !isfinite(inst->real[i])) {
            layer_log(inst, WAC_ERROR, "%s: invalid parameters: %s = %g is not finite",
                      inst->api->exit_initialization, wac_model.variables[i].name,
                      inst->real[i]);
            inst->state = ST_ERROR;
            return WAC_ERROR;
        }
    }
    if (inst->input_fault) {
        layer_log(inst, WAC_ERROR, "%s: initialisation refused: input %s was set to a "
                  "non-finite value (refused) and has not been set again",
                  inst->api->exit_initialization,
                  wac_model.variables[inst->input_fault - 1].name);
        inst->state = ST_ERROR;
        return WAC_ERROR;
    }
    inst->call = inst->api->exit_initialization;
    WacStatus s = wac_model.initialize(inst);
    if (s >= WAC_DISCARD) {
        inst->state = ST_ERROR;
        return WAC_ERROR;
    }
    inst->initialized = 1;
    inst->me_dirty = 1;
    inst->time = inst->start_time;
    inst->state = inst->type == WAC_CO_SIMULATION ? ST_STEP_COMPLETE : ST_EVENT;
    return s;
}

WacStatus wac_terminate(WacInstance *inst)
{
    inst->state = ST_TERMINATED;
    return WAC_OK;
}

WacStatus wac_reset(WacInstance *inst)
{
    reset_values(inst, wac_model.keep_cache_on_reset);
    return WAC_OK;
}

/* -- get and set ------------------------------------------------------------------------------- */
static void refresh_outputs(WacInstance *inst)
{
    if (inst->state == ST_INITIALIZATION) {
        if (inst->outputs_stale && wac_model.initial_outputs) {
            inst->outputs_stale = 0;
            if (wac_model.initial_outputs(inst) != WAC_OK)
                layer_log(inst, WAC_WARNING, "initial outputs not available yet (parameters "
                          "being set?); the verdict comes at %s",
                          inst->api->exit_initialization);
        }
    } else if ((inst->type == WAC_MODEL_EXCHANGE || wac_model.cs_direct_feedthrough) &&
               inst->initialized && inst->me_dirty && wac_model.update_outputs) {
        inst->me_dirty = 0;
        wac_model.update_outputs(inst);
    }
}

WacStatus wac_get_reals(WacInstance *inst, const char *call, const unsigned vr[], size_t nvr,
                        double value[])
{
    if (!check_vrs(inst, call, vr, nvr, WAC_REAL) || !check_values(inst, call, nvr, value))
        return WAC_ERROR;
    inst->call = call;
    refresh_outputs(inst);
    WacStatus status = WAC_OK;
    for (size_t i = 0; i < nvr; i++) {
        value[i] = is_time(inst, vr[i]) ? inst->time : inst->real[vr[i]];
        /* Model Exchange: outputs follow states the host set (finite, but possibly absurd,
         * e.g. 1e300 rad/s): an overflowing output is refused, never OK with a NaN. (In
         * Co-Simulation a step never publishes one: it is refused and the last good state
         * kept.) */
        if (inst->type == WAC_MODEL_EXCHANGE && inst->initialized && !isfinite(value[i]) &&
            status == WAC_OK) {
            layer_log(inst, WAC_ERROR, "%s: %s = %g is not finite at the states and inputs "
                      "set", call, wac_model.variables[vr[i]].name, value[i]);
            status = WAC_ERROR;
        }
    }
    return status;
}

WacStatus wac_get_ints(WacInstance *inst, const char *call, const unsigned vr[], size_t nvr,
                       int value[], WacType type)
{
    if (!check_vrs(inst, call, vr, nvr, type) || !check_values(inst, call, nvr, value))
        return WAC_ERROR;
    for (size_t i = 0; i < nvr; i++)
        value[i] = inst->integer[vr[i]];
    return WAC_OK;
}

WacStatus wac_no_variables_of_type(WacInstance *inst, const char *call, size_t nvr,
                                   const char *type_name)
{
    if (nvr) {
        layer_log(inst, WAC_ERROR, "%s: %s has no %s variables", call,
                  wac_model.model_identifier, type_name);
        return WAC_ERROR;
    }
    return WAC_OK;
}

WacStatus wac_set_reals(WacInstance *inst, const char *call, const unsigned vr[], size_t nvr,
                        const double value[])
{
    WacStatus status = WAC_OK;
    if (!check_vrs(inst, call, vr, nvr, WAC_REAL) || !check_values(inst, call, nvr, value))
        return WAC_ERROR;
    for (size_t i = 0; i < nvr; i++) {
        if (!settable(inst, call, vr[i])) {
            status = WAC_ERROR;
            continue;
        }
        const WacVariable *var = &wac_model.variables[vr[i]];
        if (!isfinite(value[i])) {
            layer_log(inst, WAC_ERROR, "%s = %g is not finite; value refused, kept %.17g",
                      var->name, value[i], inst->real[vr[i]]);
            if (var->causality == WAC_INPUT)
                inst->input_fault = (int)vr[i] + 1;   /* the next doStep is refused */
            status = WAC_ERROR;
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

WacStatus wac_set_ints(WacInstance *inst, const char *call, const unsigned vr[], size_t nvr,
                       const int value[], WacType type)
{
    WacStatus status = WAC_OK;
    if (!check_vrs(inst, call, vr, nvr, type) || !check_values(inst, call, nvr, value))
        return WAC_ERROR;
    for (size_t i = 0; i < nvr; i++) {
        if (!settable(inst, call, vr[i])) {
            status = WAC_ERROR;
            continue;
        }
        inst->integer[vr[i]] = type == WAC_BOOLEAN ? (value[i] != 0) : value[i];
    }
    inst->outputs_stale = 1;
    inst->me_dirty = 1;
    return status;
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
    if (!in) {
        layer_log(inst, WAC_ERROR, "%s: the FMU state is NULL", call);
        return 0;
    }
    if (size < sizeof h) {
        layer_log(inst, WAC_ERROR, "%s: FMU state of %lu bytes refused: too short (%lu "
                  "expected)", call, (unsigned long)size, (unsigned long)state_size());
        return 0;
    }
    memcpy(&h, in, sizeof h);
    if (h.magic != STATE_MAGIC || h.version != STATE_VERSION) {
        layer_log(inst, WAC_ERROR, "%s: not a %s FMU state (bad magic or version)", call,
                  wac_model.model_identifier);
        return 0;
    }
    if (strncmp(h.guid, wac_model.guid, GUID_FIELD) != 0) {
        layer_log(inst, WAC_ERROR, "%s: FMU state of another model (GUID %.64s, this is %s)",
                  call, h.guid, wac_model.guid);
        return 0;
    }
    if (h.total_size != size || size != state_size() || h.n_variables != wac_model.n_variables
        || h.data_size != wac_model.data_size) {
        layer_log(inst, WAC_ERROR, "%s: FMU state size %lu does not match this model's %lu",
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
                layer_log(inst, WAC_ERROR, "%s: FMU state refused: %s holds an invalid value",
                          call, var->name);
                return 0;
            }
        }
    }
    if (h.input_fault < 0 || h.input_fault > (int32_t)wac_model.n_variables ||
        (h.input_fault > 0 && wac_model.variables[h.input_fault - 1].causality != WAC_INPUT) ||
        (h.initialized != 0 && h.initialized != 1) || !isfinite(h.time) ||
        !isfinite(h.start_time) || h.reserved != 0) {
        layer_log(inst, WAC_ERROR, "%s: FMU state refused: malformed bookkeeping", call);
        return 0;
    }
    /* Running or terminated means initialised; before initialisation it cannot be. A state
     * claiming otherwise would step a model whose data block was never set up. */
    if (((h.state & (ST_RUNNING | ST_TERMINATED)) && !h.initialized) ||
        ((h.state & (ST_INSTANTIATED | ST_INITIALIZATION)) && h.initialized)) {
        layer_log(inst, WAC_ERROR, "%s: FMU state refused: machine state %s with initialised "
                  "= %d is inconsistent", call, state_name(h.state), (int)h.initialized);
        return 0;
    }
    switch (h.state) {
    case ST_INSTANTIATED: case ST_INITIALIZATION: case ST_TERMINATED: case ST_ERROR:
        break;
    case ST_STEP_COMPLETE:
        if (inst->type != WAC_CO_SIMULATION)
            goto wrong_type;
        break;
    case ST_EVENT: case ST_CONTINUOUS:
        if (inst->type != WAC_MODEL_EXCHANGE)
            goto wrong_type;
        break;
    default:
        layer_log(inst, WAC_ERROR, "%s: FMU state holds an unknown machine state %u", call,
                  (unsigned)h.state);
        return 0;
    }
    return 1;
wrong_type:
    layer_log(inst, WAC_ERROR, "%s: FMU state of a %s instance given to a %s instance", call,
              inst->type == WAC_CO_SIMULATION ? "Model Exchange" : "Co-Simulation",
              inst->type == WAC_CO_SIMULATION ? "Co-Simulation" : "Model Exchange");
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
 * SetFMUstate changes nothing, as documented. */
static WacStatus restore(WacInstance *inst, const char *call, const unsigned char *in)
{
    unsigned char *previous = NULL;
    if (wac_model.restored) {
        previous = malloc(state_size());
        if (!previous) {
            layer_log(inst, WAC_ERROR, "%s: out of memory", call);
            return WAC_ERROR;
        }
        serialize(inst, previous);
    }
    apply_state(inst, in);
    inst->call = call;
    if (wac_model.restored && wac_model.restored(inst) >= WAC_DISCARD) {
        apply_state(inst, previous);
        if (wac_model.restored(inst) >= WAC_DISCARD)   /* cannot happen: it was accepted */
            inst->state = ST_ERROR;
        free(previous);
        return WAC_ERROR;
    }
    free(previous);
    return WAC_OK;
}

WacStatus wac_get_fmu_state(WacInstance *inst, const char *call, void **state)
{
    if (!state) {
        layer_log(inst, WAC_ERROR, "%s: NULL state pointer", call);
        return WAC_ERROR;
    }
    unsigned char *blob = *state;
    if (blob) {
        char what[96];
        snprintf(what, sizeof what, "%s (reusing a state)", call);
        if (!valid_state(inst, what, blob, state_size()))
            return WAC_ERROR;
    }
    if (!blob) {
        blob = malloc(state_size());
        if (!blob) {
            layer_log(inst, WAC_ERROR, "%s: out of memory", call);
            return WAC_ERROR;
        }
    }
    serialize(inst, blob);
    *state = blob;
    return WAC_OK;
}

WacStatus wac_set_fmu_state(WacInstance *inst, const char *call, const void *state)
{
    if (!valid_state(inst, call, state, state_size()))
        return WAC_ERROR;
    return restore(inst, call, state);
}

WacStatus wac_free_fmu_state(WacInstance *inst, const char *call, void **state)
{
    if (state && *state) {
        if (!valid_state(inst, call, *state, state_size()))
            return WAC_ERROR;
        /* Wipe the magic: a host that keeps using the freed pointer (undefined behaviour)
         * most likely meets "not a ... FMU state" instead of a state that looks valid. */
        memset(*state, 0, sizeof(StateHeader));
        free(*state);
        *state = NULL;
    }
    return WAC_OK;
}

WacStatus wac_serialized_fmu_state_size(WacInstance *inst, const char *call, const void *state,
                                        size_t *size)
{
    if (!size) {
        layer_log(inst, WAC_ERROR, "%s: NULL size pointer", call);
        return WAC_ERROR;
    }
    if (!valid_state(inst, call, state, state_size()))
        return WAC_ERROR;
    *size = state_size();
    return WAC_OK;
}

WacStatus wac_serialize_fmu_state(WacInstance *inst, const char *call, const void *state,
                                  unsigned char out[], size_t size)
{
    if (!valid_state(inst, call, state, state_size()))
        return WAC_ERROR;
    if (!out) {
        layer_log(inst, WAC_ERROR, "%s: the buffer is NULL", call);
        return WAC_ERROR;
    }
    if (size < state_size()) {
        layer_log(inst, WAC_ERROR, "%s: buffer of %lu bytes, %lu needed", call,
                  (unsigned long)size, (unsigned long)state_size());
        return WAC_ERROR;
    }
    memcpy(out, state, state_size());
    return WAC_OK;
}

WacStatus wac_deserialize_fmu_state(WacInstance *inst, const char *call,
                                    const unsigned char in[], size_t size, void **state)
{
    if (!state) {
        layer_log(inst, WAC_ERROR, "%s: NULL state pointer", call);
        return WAC_ERROR;
    }
    if (!valid_state(inst, call, in, size))
        return WAC_ERROR;
    unsigned char *blob = malloc(state_size());
    if (!blob) {
        layer_log(inst, WAC_ERROR, "%s: out of memory", call);
        return WAC_ERROR;
    }
    memcpy(blob, in, state_size());
    *state = blob;
    return WAC_OK;
}

WacStatus wac_directional_derivative(WacInstance *inst, const char *call,
                                     const unsigned vr_unknown[], size_t n_unknown,
                                     const unsigned vr_known[], size_t n_known,
                                     const double dv_known[], double dv_unknown[])
{
    if (!wac_model.directional_derivative || inst->type != WAC_MODEL_EXCHANGE) {
        layer_log(inst, WAC_ERROR, "%s: not provided by %s for %s", call,
                  wac_model.model_identifier,
                  inst->type == WAC_MODEL_EXCHANGE ? "Model Exchange" : "Co-Simulation");
        return WAC_ERROR;
    }
    for (size_t i = 0; i < n_unknown + n_known; i++) {
        const unsigned vr = i < n_unknown ? (vr_unknown ? vr_unknown[i] : 0)
                                          : (vr_known ? vr_known[i - n_unknown] : 0);
        if (is_time(inst, vr)) {
            layer_log(inst, WAC_ERROR, "%s: time is neither a known nor an unknown here (the "
                      "model is time-invariant)", call);
            return WAC_ERROR;
        }
    }
    if (!check_vrs(inst, call, vr_unknown, n_unknown, WAC_REAL) ||
        !check_vrs(inst, call, vr_known, n_known, WAC_REAL))
        return WAC_ERROR;
    if ((n_known && !dv_known) || (n_unknown && !dv_unknown)) {
        const int seeds = n_known && !dv_known;
        layer_log(inst, WAC_ERROR, "%s: the %s array is NULL for %lu %s", call,
                  seeds ? "seed" : "sensitivity", (unsigned long)(seeds ? n_known : n_unknown),
                  seeds ? "knowns" : "unknowns");
        return WAC_ERROR;
    }
    if (!inst->initialized) {
        /* The model's parameters live in its data block only after initialisation: computing
         * here would return NaN with status OK. */
        layer_log(inst, WAC_ERROR, "%s: parameters not validated yet (call %s first)", call,
                  inst->api->exit_initialization);
        return WAC_ERROR;
    }
    for (size_t i = 0; i < n_known; i++) {
        if (!isfinite(dv_known[i])) {
            layer_log(inst, WAC_ERROR, "%s: seed %g of %s is not finite", call, dv_known[i],
                      wac_model.variables[vr_known[i]].name);
            return WAC_ERROR;
        }
    }
    inst->call = call;
    WacStatus s = wac_model.directional_derivative(inst, vr_unknown, n_unknown, vr_known,
                                                   n_known, dv_known, dv_unknown);
    for (size_t i = 0; s <= WAC_WARNING && i < n_unknown; i++) {
        if (!isfinite(dv_unknown[i])) {
            /* A huge seed overflows: never OK with a non-finite sensitivity. */
            layer_log(inst, WAC_ERROR, "%s: the sensitivity of %s is not finite (%g); "
                      "scale the seeds down", call, wac_model.variables[vr_unknown[i]].name,
                      dv_unknown[i]);
            s = WAC_ERROR;
        }
    }
    return s;
}

/* -- Co-Simulation ---------------------------------------------------------------------------- */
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

WacStatus wac_do_step(WacInstance *inst, const char *call, double t, double h)
{
    if (!(h > 0.0) || !isfinite(h)) {
        layer_log(inst, WAC_ERROR, "%s: communication step %g s refused: it must be "
                  "positive and finite", call, h);
        return WAC_DISCARD;
    }
    if (h > MAX_COMMUNICATION_STEP) {
        layer_log(inst, WAC_ERROR, "%s: communication step %g s refused: longer than "
                  "%g s", call, h, MAX_COMMUNICATION_STEP);
        return WAC_DISCARD;
    }
    if (!isfinite(t)) {
        layer_log(inst, WAC_ERROR, "%s: communication point %g s is not finite", call, t);
        return WAC_DISCARD;
    }
    /* FMI 2.0 (4.2.2), FMI 3.0 (4.2.1): the first step starts at startTime, every later one
     * where the last ended; going back needs SetFMUstate. A gap or overlap would silently
     * shift a time-dependent model (the reference source) against the others: refuse it, as
     * the Reference FMUs do, and change nothing (the host may retry from the right point). */
    if (!same_time(t, inst->time)) {
        layer_log(inst, WAC_ERROR, "%s: communication point %.17g s is not the FMU's "
                  "time %.17g s (the start time or the end of the last step): gaps, overlaps "
                  "and going back (without %s) are refused", call, t, inst->time,
                  inst->api->set_fmu_state);
        return WAC_ERROR;
    }
    if (inst->stop_time_defined && t + h > inst->stop_time && !same_time(t + h, inst->stop_time)) {
        layer_log(inst, WAC_ERROR, "%s: the step from %.17g s by %g s ends past the stop "
                  "time %.17g s given to %s; step refused", call, t, h, inst->stop_time,
                  inst->api->setup_experiment);
        return WAC_ERROR;
    }
    if (inst->input_fault) {
        layer_log(inst, WAC_ERROR, "step refused: input %s was set to a non-finite value "
                  "(refused; the step would use a stale input); set it again",
                  wac_model.variables[inst->input_fault - 1].name);
        return WAC_DISCARD;
    }
    inst->call = call;
    WacStatus s = wac_model.do_step(inst, t, h);
    if (s <= WAC_WARNING)
        inst->time = t + h;
    return s;
}

/* -- Model Exchange ---------------------------------------------------------------------------- */
WacStatus wac_enter_event_mode(WacInstance *inst)
{
    inst->state = ST_EVENT;
    return WAC_OK;
}

WacStatus wac_enter_continuous_time_mode(WacInstance *inst)
{
    inst->state = ST_CONTINUOUS;
    return WAC_OK;
}

WacStatus wac_set_time(WacInstance *inst, const char *call, double time)
{
    if (!isfinite(time)) {
        layer_log(inst, WAC_ERROR, "%s: time %g s is not finite", call, time);
        return WAC_ERROR;
    }
    inst->time = time;
    inst->me_dirty = 1;
    return WAC_OK;
}

static int check_state_count(WacInstance *inst, const char *call, size_t n, const void *array)
{
    if (n != wac_model.n_states) {
        layer_log(inst, WAC_ERROR, "%s: %lu states given, the model has %u", call,
                  (unsigned long)n, wac_model.n_states);
        return 0;
    }
    if (n && !array) {
        layer_log(inst, WAC_ERROR, "%s: the state array is NULL for %lu states", call,
                  (unsigned long)n);
        return 0;
    }
    return 1;
}

WacStatus wac_set_continuous_states(WacInstance *inst, const char *call, const double x[],
                                    size_t nx)
{
    if (!check_state_count(inst, call, nx, x))
        return WAC_ERROR;
    for (size_t i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            layer_log(inst, WAC_ERROR, "%s: state %lu = %g is not finite; states refused",
                      call, (unsigned long)i, x[i]);
            return WAC_ERROR;
        }
    }
    wac_model.set_states(inst, x);
    inst->me_dirty = 1;
    return WAC_OK;
}

WacStatus wac_get_derivatives(WacInstance *inst, const char *call, double dx[], size_t nx)
{
    if (!check_state_count(inst, call, nx, dx))
        return WAC_ERROR;
    if (!inst->initialized) {
        layer_log(inst, WAC_ERROR, "%s: parameters not validated yet (call %s first)", call,
                  inst->api->exit_initialization);
        return WAC_ERROR;
    }
    inst->call = call;
    return wac_model.derivatives(inst, inst->time, dx);
}

WacStatus wac_get_event_indicators(WacInstance *inst, const char *call, size_t ni)
{
    if (ni != wac_model.n_event_indicators) {
        layer_log(inst, WAC_ERROR, "%s: %lu indicators asked, the model has %u", call,
                  (unsigned long)ni, wac_model.n_event_indicators);
        return WAC_ERROR;
    }
    return WAC_OK;
}

WacStatus wac_get_continuous_states(WacInstance *inst, const char *call, double x[], size_t nx)
{
    if (!check_state_count(inst, call, nx, x))
        return WAC_ERROR;
    if (!inst->initialized && inst->state == ST_INITIALIZATION && wac_model.initial_outputs) {
        inst->call = call;
        refresh_outputs(inst);   /* initial states follow the *_start parameters */
    }
    wac_model.get_states(inst, x);
    return WAC_OK;
}

WacStatus wac_get_nominals(WacInstance *inst, const char *call, double nominals[], size_t nx)
{
    if (!check_state_count(inst, call, nx, nominals))
        return WAC_ERROR;
    for (size_t i = 0; i < nx; i++)
        nominals[i] = 1.0;
    return WAC_OK;
}
