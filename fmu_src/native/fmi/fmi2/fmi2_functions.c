/* The FMI 2.0 shim of the native WAcrobot FMUs: the fmi2* API over the instance core.
 *
 * This file owns what is FMI 2.0 only: the exported functions and their types, ALLOWED[] (the
 * single source of which FMI 2.0 call is allowed in which state), the printf-like logger, the
 * resource URI. Everything else is done by the version-neutral core (../fmi_layer.c through
 * ../wac_layer.h), which the FMI 3.0 shim shares.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model_api.h"
#include "wac_layer.h"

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

#define CS WAC_CO_SIMULATION
#define ME WAC_MODEL_EXCHANGE

/* Which call is allowed in which state (FMI 2.0 standard, sections 3.2.3 and 4.2.4). */
static const WacCallRule ALLOWED[F_COUNT] = {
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
                                   ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE, CS},
    [F_GetRealOutputDerivatives] = {"fmi2GetRealOutputDerivatives",
                                    ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR, CS},
    [F_DoStep] = {"fmi2DoStep", ST_STEP_COMPLETE, CS},
    [F_CancelStep] = {"fmi2CancelStep", ST_STEP_COMPLETE, CS},
    [F_GetStatus] = {"fmi2GetStatus", ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR, CS},
    [F_EnterEventMode] = {"fmi2EnterEventMode", ST_EVENT | ST_CONTINUOUS, ME},
    [F_NewDiscreteStates] = {"fmi2NewDiscreteStates", ST_EVENT, ME},
    [F_EnterContinuousTimeMode] = {"fmi2EnterContinuousTimeMode", ST_EVENT, ME},
    [F_CompletedIntegratorStep] = {"fmi2CompletedIntegratorStep", ST_CONTINUOUS, ME},
    [F_SetTime] = {"fmi2SetTime", ST_EVENT | ST_CONTINUOUS, ME},
    [F_SetContinuousStates] = {"fmi2SetContinuousStates", ST_CONTINUOUS, ME},
    [F_GetDerivatives] = {"fmi2GetDerivatives", ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS |
                          ST_TERMINATED | ST_ERROR, ME},
    [F_GetEventIndicators] = {"fmi2GetEventIndicators", ST_INITIALIZATION | ST_EVENT |
                              ST_CONTINUOUS | ST_TERMINATED | ST_ERROR, ME},
    [F_GetContinuousStates] = {"fmi2GetContinuousStates", ST_INITIALIZATION | ST_EVENT |
                               ST_CONTINUOUS | ST_TERMINATED | ST_ERROR, ME},
    [F_GetNominalsOfContinuousStates] = {"fmi2GetNominalsOfContinuousStates",
                                         ST_INSTANTIATED | ST_EVENT | ST_CONTINUOUS |
                                         ST_TERMINATED | ST_ERROR, ME},
};

#define NAME(call) (ALLOWED[call].name)
#define STATUS(expr) ((fmi2Status)(expr))   /* WacStatus numbers are fmi2Status's */

/* The FMI 2.0 logger treats the message as a printf format: double every '%'. */
static void emit(void (*logger)(void), void *environment, const char *instance_name, int status,
                 const char *category, const char *message)
{
    char escaped[2048];
    size_t j = 0;
    for (size_t i = 0; message[i] && j + 2 < sizeof escaped; i++) {
        if (message[i] == '%')
            escaped[j++] = '%';
        escaped[j++] = message[i];
    }
    escaped[j] = '\0';
    ((fmi2CallbackLogger)logger)(environment, instance_name, (fmi2Status)status, category,
                                 escaped);
}

static const WacApi API = {
    .emit = emit,
    .exit_initialization = "fmi2ExitInitializationMode",
    .setup_experiment = "fmi2SetupExperiment",
    .set_fmu_state = "fmi2SetFMUstate",
    .token_name = "GUID",
    .type_names = {"Real", "Integer", "Boolean"},
    .has_time_variable = 0,
};

/* -- inquire, instantiate, free -------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)visible;
    void (*logger)(void) = functions ? (void (*)(void))functions->logger : NULL;
    void *environment = functions ? functions->componentEnvironment : NULL;
    WacInterface type = fmuType == fmi2CoSimulation ? WAC_CO_SIMULATION
                        : fmuType == fmi2ModelExchange ? WAC_MODEL_EXCHANGE : (WacInterface)0;
    char *dir = wac_resource_path_from_uri(fmuResourceLocation);   /* NULL: out of memory */
    WacInstance *inst = wac_instantiate(&API, logger, environment, "fmi2Instantiate",
                                        instanceName, type, fmuGUID, dir ? dir : "", loggingOn);
    free(dir);
    return inst;
}

void fmi2FreeInstance(fmi2Component c)
{
    wac_free_instance(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    if (!wac_allowed(c, &ALLOWED[F_SetDebugLogging]))
        return fmi2Error;
    return STATUS(wac_set_debug_logging(c, NAME(F_SetDebugLogging), loggingOn, nCategories,
                                        categories));
}

/* -- initialisation, termination, reset ------------------------------------------------------ */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    if (!wac_allowed(c, &ALLOWED[F_SetupExperiment]))
        return fmi2Error;
    return STATUS(wac_setup_experiment(c, NAME(F_SetupExperiment), startTime, stopTimeDefined,
                                       stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    if (!wac_allowed(c, &ALLOWED[F_EnterInitializationMode]))
        return fmi2Error;
    return STATUS(wac_enter_initialization_mode(c));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    if (!wac_allowed(c, &ALLOWED[F_ExitInitializationMode]))
        return fmi2Error;
    return STATUS(wac_exit_initialization_mode(c));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    if (!wac_allowed(c, &ALLOWED[F_Terminate]))
        return fmi2Error;
    return STATUS(wac_terminate(c));
}

fmi2Status fmi2Reset(fmi2Component c)
{
    if (!wac_allowed(c, &ALLOWED[F_Reset]))
        return fmi2Error;
    return STATUS(wac_reset(c));
}

/* -- get and set ------------------------------------------------------------------------------- */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    if (!wac_allowed(c, &ALLOWED[F_GetReal]))
        return fmi2Error;
    return STATUS(wac_get_reals(c, NAME(F_GetReal), vr, nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    if (!wac_allowed(c, &ALLOWED[F_GetInteger]))
        return fmi2Error;
    return STATUS(wac_get_ints(c, NAME(F_GetInteger), vr, nvr, value, WAC_INTEGER));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    if (!wac_allowed(c, &ALLOWED[F_GetBoolean]))
        return fmi2Error;
    return STATUS(wac_get_ints(c, NAME(F_GetBoolean), vr, nvr, value, WAC_BOOLEAN));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    (void)vr;
    (void)value;
    if (!wac_allowed(c, &ALLOWED[F_GetString]))
        return fmi2Error;
    return STATUS(wac_no_variables_of_type(c, NAME(F_GetString), nvr, "String"));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    if (!wac_allowed(c, &ALLOWED[F_SetReal]))
        return fmi2Error;
    return STATUS(wac_set_reals(c, NAME(F_SetReal), vr, nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    if (!wac_allowed(c, &ALLOWED[F_SetInteger]))
        return fmi2Error;
    return STATUS(wac_set_ints(c, NAME(F_SetInteger), vr, nvr, value, WAC_INTEGER));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    if (!wac_allowed(c, &ALLOWED[F_SetBoolean]))
        return fmi2Error;
    return STATUS(wac_set_ints(c, NAME(F_SetBoolean), vr, nvr, value, WAC_BOOLEAN));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr;
    (void)value;
    if (!wac_allowed(c, &ALLOWED[F_SetString]))
        return fmi2Error;
    return STATUS(wac_no_variables_of_type(c, NAME(F_SetString), nvr, "String"));
}

/* -- FMU state --------------------------------------------------------------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    if (!wac_allowed(c, &ALLOWED[F_GetFMUstate]))
        return fmi2Error;
    return STATUS(wac_get_fmu_state(c, NAME(F_GetFMUstate), FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    if (!wac_allowed(c, &ALLOWED[F_SetFMUstate]))
        return fmi2Error;
    return STATUS(wac_set_fmu_state(c, NAME(F_SetFMUstate), FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    if (!wac_allowed(c, &ALLOWED[F_FreeFMUstate]))
        return fmi2Error;
    return STATUS(wac_free_fmu_state(c, NAME(F_FreeFMUstate), FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    if (!wac_allowed(c, &ALLOWED[F_SerializedFMUstateSize]))
        return fmi2Error;
    return STATUS(wac_serialized_fmu_state_size(c, NAME(F_SerializedFMUstateSize), FMUstate,
                                                size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    if (!wac_allowed(c, &ALLOWED[F_SerializeFMUstate]))
        return fmi2Error;
    return STATUS(wac_serialize_fmu_state(c, NAME(F_SerializeFMUstate), FMUstate,
                                          (unsigned char *)serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    if (!wac_allowed(c, &ALLOWED[F_DeSerializeFMUstate]))
        return fmi2Error;
    return STATUS(wac_deserialize_fmu_state(c, NAME(F_DeSerializeFMUstate),
                                            (const unsigned char *)serializedState, size,
                                            FMUstate));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    if (!wac_allowed(c, &ALLOWED[F_GetDirectionalDerivative]))
        return fmi2Error;
    return STATUS(wac_directional_derivative(c, NAME(F_GetDirectionalDerivative), vUnknown_ref,
                                             nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown));
}

/* -- Co-Simulation ---------------------------------------------------------------------------- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)order;
    (void)value;
    if (!wac_allowed(c, &ALLOWED[F_SetRealInputDerivatives]))
        return fmi2Error;
    if (nvr) {
        wac_layer_log(c, WAC_ERROR, "fmi2SetRealInputDerivatives: %s holds its inputs constant "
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
    if (!wac_allowed(c, &ALLOWED[F_GetRealOutputDerivatives]))
        return fmi2Error;
    if (nvr) {
        wac_layer_log(c, WAC_ERROR, "fmi2GetRealOutputDerivatives: not provided "
                      "(maxOutputDerivativeOrder = 0)");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!wac_allowed(c, &ALLOWED[F_DoStep]))
        return fmi2Error;
    return STATUS(wac_do_step(c, NAME(F_DoStep), currentCommunicationPoint,
                              communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    if (!wac_allowed(c, &ALLOWED[F_CancelStep]))
        return fmi2Error;
    wac_layer_log(c, WAC_ERROR, "fmi2CancelStep: doStep is synchronous here; nothing to cancel");
    return fmi2Error;
}

static fmi2Status no_status(fmi2Component c, const char *what)
{
    if (!wac_allowed(c, &ALLOWED[F_GetStatus]))
        return fmi2Error;
    wac_layer_log(c, WAC_DISCARD, "%s: no asynchronous step, no status to report", what);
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
    if (s == fmi2LastSuccessfulTime && value && wac_allowed(c, &ALLOWED[F_GetStatus])) {
        *value = wac_time(c);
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
    if (s == fmi2Terminated && value && wac_allowed(c, &ALLOWED[F_GetStatus])) {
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
    if (!wac_allowed(c, &ALLOWED[F_EnterEventMode]))
        return fmi2Error;
    return STATUS(wac_enter_event_mode(c));
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    if (!wac_allowed(c, &ALLOWED[F_NewDiscreteStates]))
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
    if (!wac_allowed(c, &ALLOWED[F_EnterContinuousTimeMode]))
        return fmi2Error;
    return STATUS(wac_enter_continuous_time_mode(c));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!wac_allowed(c, &ALLOWED[F_CompletedIntegratorStep]))
        return fmi2Error;
    if (enterEventMode)
        *enterEventMode = fmi2False;
    if (terminateSimulation)
        *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    if (!wac_allowed(c, &ALLOWED[F_SetTime]))
        return fmi2Error;
    return STATUS(wac_set_time(c, NAME(F_SetTime), time));
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    if (!wac_allowed(c, &ALLOWED[F_SetContinuousStates]))
        return fmi2Error;
    return STATUS(wac_set_continuous_states(c, NAME(F_SetContinuousStates), x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    if (!wac_allowed(c, &ALLOWED[F_GetDerivatives]))
        return fmi2Error;
    return STATUS(wac_get_derivatives(c, NAME(F_GetDerivatives), derivatives, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators;
    if (!wac_allowed(c, &ALLOWED[F_GetEventIndicators]))
        return fmi2Error;
    return STATUS(wac_get_event_indicators(c, NAME(F_GetEventIndicators), ni));
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    if (!wac_allowed(c, &ALLOWED[F_GetContinuousStates]))
        return fmi2Error;
    return STATUS(wac_get_continuous_states(c, NAME(F_GetContinuousStates), x, nx));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    if (!wac_allowed(c, &ALLOWED[F_GetNominalsOfContinuousStates]))
        return fmi2Error;
    return STATUS(wac_get_nominals(c, NAME(F_GetNominalsOfContinuousStates), x_nominal, nx));
}
