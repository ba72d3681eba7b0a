/* The FMI 3.0 shim of the native WAcrobot FMUs: the fmi3* API over the instance core.
 *
 * This file owns what is FMI 3.0 only: every function of fmi3Functions.h (fmpy binds them all
 * when it loads a binary), ALLOWED[] (the single source of which FMI 3.0 call is allowed in
 * which state), the logger without printf semantics, the Float64/Int32/Boolean types, the
 * independent variable `time` (value reference = the model's variable count), Step Mode.
 * The model, the FMU state format and all checks are the core's (../fmi_layer.c through
 * ../wac_layer.h), shared with the FMI 2.0 shim.
 *
 * Supported: Model Exchange (no event indicators, no discrete states) and Co-Simulation
 * without Event Mode, early return or intermediate update; FMU state get/set/serialise;
 * directional derivatives (ME). Not supported, refused with fmi3Error and a log line naming the
 * reason: Scheduled Execution, clocks and their intervals and shifts, Configuration Mode (no
 * structural parameters), adjoint derivatives, variable dependencies at run time (they are in
 * modelDescription.xml), Event Mode in Co-Simulation (fmi3InstantiateCoSimulation with
 * eventModeUsed returns NULL), required intermediate variables. earlyReturnAllowed is
 * accepted: a step never returns early (mightReturnEarlyFromDoStep = false).
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model_api.h"
#include "wac_layer.h"

typedef enum {
    F_SetDebugLogging, F_EnterInitializationMode, F_ExitInitializationMode, F_EnterEventMode,
    F_Terminate, F_Reset, F_GetFloat64, F_GetInt32, F_GetBoolean, F_GetOther, F_SetFloat64,
    F_SetInt32, F_SetBoolean, F_SetOther, F_GetFMUState, F_SetFMUState, F_FreeFMUState,
    F_SerializedFMUStateSize, F_SerializeFMUState, F_DeserializeFMUState,
    F_GetDirectionalDerivative, F_EvaluateDiscreteStates, F_UpdateDiscreteStates,
    /* ME */
    F_EnterContinuousTimeMode, F_CompletedIntegratorStep, F_SetTime, F_SetContinuousStates,
    F_GetContinuousStateDerivatives, F_GetEventIndicators, F_GetContinuousStates,
    F_GetNominalsOfContinuousStates, F_GetNumberOfEventIndicators, F_GetNumberOfContinuousStates,
    /* CS */
    F_EnterStepMode, F_GetOutputDerivatives, F_DoStep,
    F_COUNT
} Call;

#define CS WAC_CO_SIMULATION
#define ME WAC_MODEL_EXCHANGE
#define ST_SETTABLE_DISCRETE (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_EVENT)
#define ST_ME_EVALUATE (ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS | ST_TERMINATED | ST_ERROR)

/* Which call is allowed in which state (FMI 3.0 standard, 3.2 and 4.2; the FMI 2.0 rules where
 * FMI 3.0 leaves the FMU a choice, so that both builds behave alike). ST_STEP_COMPLETE is
 * FMI 3.0's Step Mode. Co-Simulation never enters Event Mode here (no hasEventMode), so
 * fmi3EnterStepMode has no state to be called in. */
static const WacCallRule ALLOWED[F_COUNT] = {
    [F_SetDebugLogging] = {"fmi3SetDebugLogging", ST_ANY, 0},
    [F_EnterInitializationMode] = {"fmi3EnterInitializationMode", ST_INSTANTIATED, 0},
    [F_ExitInitializationMode] = {"fmi3ExitInitializationMode", ST_INITIALIZATION, 0},
    [F_EnterEventMode] = {"fmi3EnterEventMode", ST_CONTINUOUS, ME},
    [F_Terminate] = {"fmi3Terminate", ST_RUNNING, 0},
    [F_Reset] = {"fmi3Reset", ST_ANY, 0},
    [F_GetFloat64] = {"fmi3GetFloat64", ST_READABLE, 0},
    [F_GetInt32] = {"fmi3GetInt32", ST_READABLE, 0},
    [F_GetBoolean] = {"fmi3GetBoolean", ST_READABLE, 0},
    [F_GetOther] = {"fmi3Get", ST_READABLE, 0},   /* Float32, Int8 .. UInt64, String, Binary */
    [F_SetFloat64] = {"fmi3SetFloat64", ST_INSTANTIATED | ST_INITIALIZATION | ST_RUNNING, 0},
    [F_SetInt32] = {"fmi3SetInt32", ST_SETTABLE_DISCRETE, 0},
    [F_SetBoolean] = {"fmi3SetBoolean", ST_SETTABLE_DISCRETE, 0},
    [F_SetOther] = {"fmi3Set", ST_SETTABLE_DISCRETE | ST_CONTINUOUS, 0},
    [F_GetFMUState] = {"fmi3GetFMUState", ST_ANY, 0},
    [F_SetFMUState] = {"fmi3SetFMUState", ST_ANY, 0},
    [F_FreeFMUState] = {"fmi3FreeFMUState", ST_ANY, 0},
    [F_SerializedFMUStateSize] = {"fmi3SerializedFMUStateSize", ST_ANY, 0},
    [F_SerializeFMUState] = {"fmi3SerializeFMUState", ST_ANY, 0},
    [F_DeserializeFMUState] = {"fmi3DeserializeFMUState", ST_ANY, 0},
    [F_GetDirectionalDerivative] = {"fmi3GetDirectionalDerivative", ST_READABLE, 0},
    [F_EvaluateDiscreteStates] = {"fmi3EvaluateDiscreteStates", ST_EVENT, ME},
    [F_UpdateDiscreteStates] = {"fmi3UpdateDiscreteStates", ST_EVENT, ME},
    [F_EnterContinuousTimeMode] = {"fmi3EnterContinuousTimeMode", ST_EVENT, ME},
    [F_CompletedIntegratorStep] = {"fmi3CompletedIntegratorStep", ST_CONTINUOUS, ME},
    [F_SetTime] = {"fmi3SetTime", ST_EVENT | ST_CONTINUOUS, ME},
    [F_SetContinuousStates] = {"fmi3SetContinuousStates", ST_CONTINUOUS, ME},
    [F_GetContinuousStateDerivatives] = {"fmi3GetContinuousStateDerivatives", ST_ME_EVALUATE,
                                         ME},
    [F_GetEventIndicators] = {"fmi3GetEventIndicators", ST_ME_EVALUATE, ME},
    [F_GetContinuousStates] = {"fmi3GetContinuousStates", ST_ME_EVALUATE, ME},
    [F_GetNominalsOfContinuousStates] = {"fmi3GetNominalsOfContinuousStates",
                                         ST_INSTANTIATED | ST_ME_EVALUATE, ME},
    [F_GetNumberOfEventIndicators] = {"fmi3GetNumberOfEventIndicators", ST_ANY, ME},
    [F_GetNumberOfContinuousStates] = {"fmi3GetNumberOfContinuousStates", ST_ANY, ME},
    [F_EnterStepMode] = {"fmi3EnterStepMode", ST_EVENT, CS},
    [F_GetOutputDerivatives] = {"fmi3GetOutputDerivatives",
                                ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR, CS},
    [F_DoStep] = {"fmi3DoStep", ST_STEP_COMPLETE, CS},
};

#define NAME(call) (ALLOWED[call].name)
#define STATUS(expr) ((fmi3Status)(expr))   /* WacStatus numbers are fmi3Status's */

/* The FMI 3.0 logger takes the message as it is (no printf format); it has no instance name
 * argument (the host knows the instance by its environment). */
static void emit(void (*logger)(void), void *environment, const char *instance_name, int status,
                 const char *category, const char *message)
{
    (void)instance_name;
    ((fmi3LogMessageCallback)logger)(environment, (fmi3Status)status, category, message);
}

static const WacApi API = {
    .emit = emit,
    .exit_initialization = "fmi3ExitInitializationMode",
    .setup_experiment = "fmi3EnterInitializationMode",
    .set_fmu_state = "fmi3SetFMUState",
    .token_name = "instantiationToken",
    .type_names = {"Float64", "Int32", "Boolean"},
    .has_time_variable = 1,
};

/* A function outside what these FMUs support: fmi3Error and one line saying why. */
static fmi3Status unsupported(fmi3Instance instance, const char *call, const char *why)
{
    if (wac_is_instance(instance))
        wac_layer_log(instance, WAC_ERROR, "%s is not supported by %s: %s", call,
                      wac_model.model_identifier, why);
    return fmi3Error;
}

#define NO_CLOCKS "it has no clocks (no Scheduled Execution, no clocked variables)"

/* FMI 3.0 passes the number of values apart from the number of value references; without
 * array variables they are equal. */
static int counts_match(fmi3Instance instance, const char *call, size_t nvr, size_t n_values)
{
    if (nvr != n_values) {
        wac_layer_log(instance, WAC_ERROR, "%s: %lu values for %lu value references (%s has "
                      "no array variables: one value each)", call, (unsigned long)n_values,
                      (unsigned long)nvr, wac_model.model_identifier);
        return 0;
    }
    return 1;
}

/* -- inquire, instantiate, free -------------------------------------------------------------- */
const char *fmi3GetVersion(void) { return fmi3Version; }

static void refuse_before_instance(fmi3LogMessageCallback logMessage,
                                   fmi3InstanceEnvironment environment, const char *message)
{
    if (logMessage)
        emit((void (*)(void))logMessage, environment, NULL, WAC_ERROR, "logStatusError",
             message);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)visible;
    return wac_instantiate(&API, (void (*)(void))logMessage, instanceEnvironment,
                           "fmi3InstantiateModelExchange", instanceName, WAC_MODEL_EXCHANGE,
                           instantiationToken, resourcePath, loggingOn);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)visible;
    (void)earlyReturnAllowed;              /* allowed, never done: no step returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;              /* never called: providesIntermediateUpdate = false */
    if (eventModeUsed) {
        refuse_before_instance(logMessage, instanceEnvironment,
                               "fmi3InstantiateCoSimulation: Event Mode is not supported "
                               "(hasEventMode = false in modelDescription.xml); instantiate "
                               "with eventModeUsed = false");
        return NULL;
    }
    if (nRequiredIntermediateVariables) {
        refuse_before_instance(logMessage, instanceEnvironment,
                               "fmi3InstantiateCoSimulation: intermediate variables cannot be "
                               "required (providesIntermediateUpdate = false in "
                               "modelDescription.xml)");
        return NULL;
    }
    return wac_instantiate(&API, (void (*)(void))logMessage, instanceEnvironment,
                           "fmi3InstantiateCoSimulation", instanceName, WAC_CO_SIMULATION,
                           instantiationToken, resourcePath, loggingOn);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    refuse_before_instance(logMessage, instanceEnvironment,
                           "fmi3InstantiateScheduledExecution: Scheduled Execution is not "
                           "supported (modelDescription.xml has no <ScheduledExecution>)");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    wac_free_instance(instance);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    if (!wac_allowed(instance, &ALLOWED[F_SetDebugLogging]))
        return fmi3Error;
    return STATUS(wac_set_debug_logging(instance, NAME(F_SetDebugLogging), loggingOn,
                                        nCategories, categories));
}

/* -- initialisation, termination, reset ------------------------------------------------------ */
fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    if (!wac_allowed(instance, &ALLOWED[F_EnterInitializationMode]))
        return fmi3Error;
    WacStatus s = wac_setup_experiment(instance, NAME(F_EnterInitializationMode), startTime,
                                       stopTimeDefined, stopTime);
    if (s != WAC_OK)
        return STATUS(s);
    return STATUS(wac_enter_initialization_mode(instance));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    if (!wac_allowed(instance, &ALLOWED[F_ExitInitializationMode]))
        return fmi3Error;
    return STATUS(wac_exit_initialization_mode(instance));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    if (wac_is_instance(instance) && wac_interface(instance) == WAC_CO_SIMULATION) {
        wac_layer_log(instance, WAC_ERROR, "fmi3EnterEventMode: Event Mode is not supported in "
                      "Co-Simulation (hasEventMode = false)");
        return fmi3Error;
    }
    if (!wac_allowed(instance, &ALLOWED[F_EnterEventMode]))
        return fmi3Error;
    return STATUS(wac_enter_event_mode(instance));
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    if (!wac_allowed(instance, &ALLOWED[F_Terminate]))
        return fmi3Error;
    return STATUS(wac_terminate(instance));
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    if (!wac_allowed(instance, &ALLOWED[F_Reset]))
        return fmi3Error;
    return STATUS(wac_reset(instance));
}

/* -- get and set: the types the models have ---------------------------------------------------- */
fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetFloat64]) ||
        !counts_match(instance, NAME(F_GetFloat64), nValueReferences, nValues))
        return fmi3Error;
    return STATUS(wac_get_reals(instance, NAME(F_GetFloat64), valueReferences, nValueReferences,
                                values));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    if (!wac_allowed(instance, &ALLOWED[F_SetFloat64]) ||
        !counts_match(instance, NAME(F_SetFloat64), nValueReferences, nValues))
        return fmi3Error;
    return STATUS(wac_set_reals(instance, NAME(F_SetFloat64), valueReferences, nValueReferences,
                                values));
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetInt32]) ||
        !counts_match(instance, NAME(F_GetInt32), nValueReferences, nValues))
        return fmi3Error;
    return STATUS(wac_get_ints(instance, NAME(F_GetInt32), valueReferences, nValueReferences,
                               values, WAC_INTEGER));
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    if (!wac_allowed(instance, &ALLOWED[F_SetInt32]) ||
        !counts_match(instance, NAME(F_SetInt32), nValueReferences, nValues))
        return fmi3Error;
    return STATUS(wac_set_ints(instance, NAME(F_SetInt32), valueReferences, nValueReferences,
                               values, WAC_INTEGER));
}

/* fmi3Boolean is C's bool (one byte); the core keeps Booleans as 0/1 ints. */
fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetBoolean]) ||
        !counts_match(instance, NAME(F_GetBoolean), nValueReferences, nValues))
        return fmi3Error;
    if (nValueReferences && !values)   /* the core checks the references, then says so */
        return STATUS(wac_get_ints(instance, NAME(F_GetBoolean), valueReferences,
                                   nValueReferences, NULL, WAC_BOOLEAN));
    int *buffer = malloc((nValueReferences ? nValueReferences : 1) * sizeof *buffer);
    if (!buffer) {
        wac_layer_log(instance, WAC_ERROR, "fmi3GetBoolean: out of memory");
        return fmi3Error;
    }
    WacStatus s = wac_get_ints(instance, NAME(F_GetBoolean), valueReferences, nValueReferences,
                               buffer, WAC_BOOLEAN);
    if (s == WAC_OK)
        for (size_t i = 0; i < nValueReferences; i++)
            values[i] = buffer[i] != 0;
    free(buffer);
    return STATUS(s);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    if (!wac_allowed(instance, &ALLOWED[F_SetBoolean]) ||
        !counts_match(instance, NAME(F_SetBoolean), nValueReferences, nValues))
        return fmi3Error;
    if (nValueReferences && !values)
        return STATUS(wac_set_ints(instance, NAME(F_SetBoolean), valueReferences,
                                   nValueReferences, NULL, WAC_BOOLEAN));
    int *buffer = malloc((nValueReferences ? nValueReferences : 1) * sizeof *buffer);
    if (!buffer) {
        wac_layer_log(instance, WAC_ERROR, "fmi3SetBoolean: out of memory");
        return fmi3Error;
    }
    for (size_t i = 0; i < nValueReferences; i++)
        buffer[i] = values[i] ? 1 : 0;
    WacStatus s = wac_set_ints(instance, NAME(F_SetBoolean), valueReferences, nValueReferences,
                               buffer, WAC_BOOLEAN);
    free(buffer);
    return STATUS(s);
}

/* -- get and set: the types the models do not have --------------------------------------------- */
static fmi3Status no_get(fmi3Instance instance, const char *call, size_t nvr, size_t n_values,
                         const char *type)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetOther]) ||
        !counts_match(instance, call, nvr, n_values))
        return fmi3Error;
    return STATUS(wac_no_variables_of_type(instance, call, nvr, type));
}

static fmi3Status no_set(fmi3Instance instance, const char *call, size_t nvr, size_t n_values,
                         const char *type)
{
    if (!wac_allowed(instance, &ALLOWED[F_SetOther]) ||
        !counts_match(instance, call, nvr, n_values))
        return fmi3Error;
    return STATUS(wac_no_variables_of_type(instance, call, nvr, type));
}

#define NO_VARIABLES(T, CTYPE)                                                                    \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],     \
                          size_t nValueReferences, CTYPE values[], size_t nValues)               \
    {                                                                                             \
        (void)valueReferences;                                                                    \
        (void)values;                                                                             \
        return no_get(instance, "fmi3Get" #T, nValueReferences, nValues, #T);                     \
    }                                                                                             \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],     \
                          size_t nValueReferences, const CTYPE values[], size_t nValues)         \
    {                                                                                             \
        (void)valueReferences;                                                                    \
        (void)values;                                                                             \
        return no_set(instance, "fmi3Set" #T, nValueReferences, nValues, #T);                     \
    }

NO_VARIABLES(Float32, fmi3Float32)
NO_VARIABLES(Int8, fmi3Int8)
NO_VARIABLES(UInt8, fmi3UInt8)
NO_VARIABLES(Int16, fmi3Int16)
NO_VARIABLES(UInt16, fmi3UInt16)
NO_VARIABLES(UInt32, fmi3UInt32)
NO_VARIABLES(Int64, fmi3Int64)
NO_VARIABLES(UInt64, fmi3UInt64)
NO_VARIABLES(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues)
{
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    return no_get(instance, "fmi3GetBinary", nValueReferences, nValues, "Binary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    return no_set(instance, "fmi3SetBinary", nValueReferences, nValues, "Binary");
}

/* -- clocks, Scheduled Execution, configuration, dependencies: not supported ------------------- */
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)values;
    return unsupported(instance, "fmi3GetClock", NO_CLOCKS);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)values;
    return unsupported(instance, "fmi3SetClock", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference;
    (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition",
                       "Scheduled Execution is not provided");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterConfigurationMode",
                       "it has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3ExitConfigurationMode",
                       "it has no structural parameters");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference;
    (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies",
                       "the dependencies are those of <ModelStructure> in modelDescription.xml");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies",
                       "the dependencies are those of <ModelStructure> in modelDescription.xml");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative",
                       "providesAdjointDerivatives = false (directional derivatives are "
                       "provided in Model Exchange)");
}

/* -- FMU state --------------------------------------------------------------------------------- */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetFMUState]))
        return fmi3Error;
    return STATUS(wac_get_fmu_state(instance, NAME(F_GetFMUState), FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    if (!wac_allowed(instance, &ALLOWED[F_SetFMUState]))
        return fmi3Error;
    return STATUS(wac_set_fmu_state(instance, NAME(F_SetFMUState), FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    if (!wac_allowed(instance, &ALLOWED[F_FreeFMUState]))
        return fmi3Error;
    return STATUS(wac_free_fmu_state(instance, NAME(F_FreeFMUState), FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    if (!wac_allowed(instance, &ALLOWED[F_SerializedFMUStateSize]))
        return fmi3Error;
    return STATUS(wac_serialized_fmu_state_size(instance, NAME(F_SerializedFMUStateSize),
                                                FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    if (!wac_allowed(instance, &ALLOWED[F_SerializeFMUState]))
        return fmi3Error;
    return STATUS(wac_serialize_fmu_state(instance, NAME(F_SerializeFMUState), FMUState,
                                          serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    if (!wac_allowed(instance, &ALLOWED[F_DeserializeFMUState]))
        return fmi3Error;
    return STATUS(wac_deserialize_fmu_state(instance, NAME(F_DeserializeFMUState),
                                            serializedState, size, FMUState));
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetDirectionalDerivative]))
        return fmi3Error;
    if (nSeed != nKnowns || nSensitivity != nUnknowns) {
        wac_layer_log(instance, WAC_ERROR, "fmi3GetDirectionalDerivative: %lu seeds for %lu "
                      "knowns, %lu sensitivities for %lu unknowns (no array variables: one "
                      "each)", (unsigned long)nSeed, (unsigned long)nKnowns,
                      (unsigned long)nSensitivity, (unsigned long)nUnknowns);
        return fmi3Error;
    }
    return STATUS(wac_directional_derivative(instance, NAME(F_GetDirectionalDerivative),
                                             unknowns, nUnknowns, knowns, nKnowns, seed,
                                             sensitivity));
}

/* -- events (Model Exchange: no event indicators, no discrete states) ------------------------- */
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    if (!wac_allowed(instance, &ALLOWED[F_EvaluateDiscreteStates]))
        return fmi3Error;
    return fmi3OK;   /* no discrete states to evaluate */
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    if (!wac_allowed(instance, &ALLOWED[F_UpdateDiscreteStates]))
        return fmi3Error;
    if (discreteStatesNeedUpdate)
        *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation)
        *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged)
        *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged)
        *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined)
        *nextEventTimeDefined = fmi3False;
    if (nextEventTime)
        *nextEventTime = 0.0;
    return fmi3OK;
}

/* -- Model Exchange ---------------------------------------------------------------------------- */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    if (!wac_allowed(instance, &ALLOWED[F_EnterContinuousTimeMode]))
        return fmi3Error;
    return STATUS(wac_enter_continuous_time_mode(instance));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!wac_allowed(instance, &ALLOWED[F_CompletedIntegratorStep]))
        return fmi3Error;
    if (enterEventMode)
        *enterEventMode = fmi3False;
    if (terminateSimulation)
        *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    if (!wac_allowed(instance, &ALLOWED[F_SetTime]))
        return fmi3Error;
    return STATUS(wac_set_time(instance, NAME(F_SetTime), time));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    if (!wac_allowed(instance, &ALLOWED[F_SetContinuousStates]))
        return fmi3Error;
    return STATUS(wac_set_continuous_states(instance, NAME(F_SetContinuousStates),
                                            continuousStates, nContinuousStates));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetContinuousStateDerivatives]))
        return fmi3Error;
    return STATUS(wac_get_derivatives(instance, NAME(F_GetContinuousStateDerivatives),
                                      derivatives, nContinuousStates));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    (void)eventIndicators;
    if (!wac_allowed(instance, &ALLOWED[F_GetEventIndicators]))
        return fmi3Error;
    return STATUS(wac_get_event_indicators(instance, NAME(F_GetEventIndicators),
                                           nEventIndicators));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetContinuousStates]))
        return fmi3Error;
    return STATUS(wac_get_continuous_states(instance, NAME(F_GetContinuousStates),
                                            continuousStates, nContinuousStates));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetNominalsOfContinuousStates]))
        return fmi3Error;
    return STATUS(wac_get_nominals(instance, NAME(F_GetNominalsOfContinuousStates), nominals,
                                   nContinuousStates));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetNumberOfEventIndicators]))
        return fmi3Error;
    if (!nEventIndicators) {
        wac_layer_log(instance, WAC_ERROR, "fmi3GetNumberOfEventIndicators: NULL pointer for "
                      "the count");
        return fmi3Error;
    }
    *nEventIndicators = wac_model.n_event_indicators;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    if (!wac_allowed(instance, &ALLOWED[F_GetNumberOfContinuousStates]))
        return fmi3Error;
    if (!nContinuousStates) {
        wac_layer_log(instance, WAC_ERROR, "fmi3GetNumberOfContinuousStates: NULL pointer for "
                      "the count");
        return fmi3Error;
    }
    *nContinuousStates = wac_model.n_states;
    return fmi3OK;
}

/* -- Co-Simulation ---------------------------------------------------------------------------- */
fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    if (!wac_allowed(instance, &ALLOWED[F_EnterStepMode]))
        return fmi3Error;
    return fmi3Error;   /* unreachable: Co-Simulation never is in Event Mode here */
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)valueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    if (!wac_allowed(instance, &ALLOWED[F_GetOutputDerivatives]))
        return fmi3Error;
    if (nValueReferences) {
        wac_layer_log(instance, WAC_ERROR, "fmi3GetOutputDerivatives: not provided "
                      "(maxOutputDerivativeOrder = 0)");
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!wac_allowed(instance, &ALLOWED[F_DoStep]))
        return fmi3Error;
    WacStatus s = wac_do_step(instance, NAME(F_DoStep), currentCommunicationPoint,
                              communicationStepSize);
    if (eventHandlingNeeded)
        *eventHandlingNeeded = fmi3False;
    if (terminateSimulation)
        *terminateSimulation = fmi3False;
    if (earlyReturn)
        *earlyReturn = fmi3False;
    if (lastSuccessfulTime)
        *lastSuccessfulTime = wac_time(instance);
    return STATUS(s);
}
