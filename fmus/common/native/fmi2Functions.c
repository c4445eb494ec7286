/*
 * fmi2Functions.c: the FMI 2.0 co-simulation interface of every native FMU of the project, over the
 * generic model interface of model.h.
 *
 * Each function first checks that it may be called in the current interface state (FMI 2.0
 * section 4.2.4, the table of allowed calls per state: the MASK_ constants below), then does its
 * work through model.h.  Any refusal is fmi2Error with a message through the host's logger, and
 * moves the instance to the Error state of the standard (section 2.1.3: after fmi2Error the
 * simulation cannot go on with this instance; the host may read variables, restore an FMU state,
 * fmi2Reset or free it).  Nothing here returns fmi2Fatal: NULL pointers are checked, not followed.
 *
 * Memory: the one ModelInstance comes from the host's allocateMemory in fmi2Instantiate and goes back
 * in fmi2FreeInstance; FMU state copies come from the pool inside the instance.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "fmi2Functions.h"

#include "model.h"

#define ALWAYS (StateStartAndEnd | StateInstantiated | StateInitializationMode | StateStepMode | StateTerminated | StateError)
#define ANY_INSTANCE (StateInstantiated | StateInitializationMode | StateStepMode | StateTerminated | StateError)

#define MASK_fmi2SetDebugLogging ANY_INSTANCE
#define MASK_fmi2FreeInstance ANY_INSTANCE
#define MASK_fmi2SetupExperiment StateInstantiated
#define MASK_fmi2EnterInitializationMode StateInstantiated
#define MASK_fmi2ExitInitializationMode StateInitializationMode
#define MASK_fmi2Terminate StateStepMode
#define MASK_fmi2Reset ANY_INSTANCE
#define MASK_fmi2Get (StateInitializationMode | StateStepMode | StateTerminated | StateError)
#define MASK_fmi2Set (StateInstantiated | StateInitializationMode | StateStepMode)
#define MASK_fmi2FMUstate ANY_INSTANCE
#define MASK_fmi2GetFMUstate (StateInstantiated | StateInitializationMode | StateStepMode | StateTerminated)
#define MASK_fmi2DoStep StateStepMode
#define MASK_fmi2GetStatus (StateStepMode | StateTerminated)

/* What the instance keeps of the host for its logger. */
typedef struct {
    fmi2CallbackFunctions functions;
} Fmi2Context;

typedef struct {
    ModelInstance model;
    Fmi2Context context;
} Fmi2Instance;

static fmi2Status to_fmi2(Status status)
{
    switch (status) {
    case OK: return fmi2OK;
    case Warning: return fmi2Warning;
    case Discard: return fmi2Discard;
    case Error: return fmi2Error;
    default: return fmi2Fatal;
    }
}

static void log_to_host(ModelInstance *m, Status status, const char *category, const char *message)
{
    const Fmi2Context *context = (const Fmi2Context *)m->fmi_context;
    /* Errors and warnings always reach the host; everything else only with logging on. */
    if (!context || !context->functions.logger || (status < Warning && !m->logging_on)) return;
    context->functions.logger(context->functions.componentEnvironment, m->instance_name, to_fmi2(status), category,
                              "%s", message);
}

/* A refused call leaves the instance in the standard's Error state. */
static fmi2Status finish(ModelInstance *m, Status status)
{
    if (status >= Error) m->state = StateError;
    return to_fmi2(status);
}

#define INSTANCE(c) ((ModelInstance *)(c))

#define BEGIN(function, mask)                                                                                     \
    ModelInstance *m = INSTANCE(c);                                                                               \
    if (!m) return fmi2Error;                                                                                     \
    if (!model_allowed(m, #function, (mask))) return finish(m, Error)

/* ---- types platform, version, logging ------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    BEGIN(fmi2SetDebugLogging, MASK_fmi2SetDebugLogging);
    static const char *const known[] = {"logStatusError", "logStatusWarning", "logEvents"};
    if (nCategories > 0 && !categories) {
        model_error(m, "fmi2SetDebugLogging: NULL category list");
        return finish(m, Error);
    }
    for (size_t i = 0; i < nCategories; i++) {
        int found = 0;
        for (size_t j = 0; j < sizeof known / sizeof known[0]; j++)
            if (categories[i] && strcmp(categories[i], known[j]) == 0) found = 1;
        if (!found) { /* a debug setting is no reason to stop the simulation: a warning */
            model_log(m, Warning, "logStatusWarning",
                      "fmi2SetDebugLogging: unknown log category %s (known: logStatusError, logStatusWarning, "
                      "logEvents)", categories[i] ? categories[i] : "(NULL)");
            m->logging_on = loggingOn != fmi2False;
            return fmi2Warning;
        }
    }
    m->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

/* ---- instantiation ------------------------------------------------------------------------------- */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation; /* the native FMUs need no resources */
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "%s: fmi2Instantiate: allocateMemory and freeMemory callbacks are required",
                              instanceName ? instanceName : "");
        return NULL;
    }
    const char *name = instanceName ? instanceName : "";
    if (fmuType != fmi2CoSimulation) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              "%s: fmi2Instantiate: %s is a co-simulation FMU only (fmuType %d refused)", name,
                              model_identifier, (int)fmuType);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, model_instantiation_token) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              "%s: fmi2Instantiate: GUID %s is not this FMU's %s (a model description of another "
                              "build?)", name, fmuGUID ? fmuGUID : "(NULL)", model_instantiation_token);
        return NULL;
    }
    Fmi2Instance *instance = (Fmi2Instance *)functions->allocateMemory(1, sizeof(Fmi2Instance));
    if (!instance) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              "%s: fmi2Instantiate: out of memory (%lu bytes)", name,
                              (unsigned long)sizeof(Fmi2Instance));
        return NULL;
    }
    instance->context.functions = *functions;
    model_initialize_instance(&instance->model, 2, name, loggingOn != fmi2False, log_to_host, &instance->context);
    return (fmi2Component)instance;
}

void fmi2FreeInstance(fmi2Component c)
{
    Fmi2Instance *instance = (Fmi2Instance *)c;
    if (!instance) return;
    fmi2CallbackFreeMemory free_memory = instance->context.functions.freeMemory;
    /* a host that uses it after this finds no logger and state 0 (the model data is not cleared: see
     * model_initialize_instance) */
    memset(&instance->model, 0, offsetof(ModelInstance, data));
    memset(&instance->context, 0, sizeof instance->context);
    free_memory(instance);
}

/* ---- initialisation, termination, reset ---------------------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    BEGIN(fmi2SetupExperiment, MASK_fmi2SetupExperiment);
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        model_error(m, "fmi2SetupExperiment: start time %g s and stop time %g s are not a valid interval", startTime,
                    stopTime);
        return finish(m, Error);
    }
    m->time = m->start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN(fmi2EnterInitializationMode, MASK_fmi2EnterInitializationMode);
    m->state = StateInitializationMode;
    m->initial_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN(fmi2ExitInitializationMode, MASK_fmi2ExitInitializationMode);
    model_clear_status(m);
    Status status = model_exit_initialization(m);
    if (status <= Warning) m->state = StateStepMode;
    return finish(m, status);
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN(fmi2Terminate, MASK_fmi2Terminate);
    m->state = StateTerminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN(fmi2Reset, MASK_fmi2Reset);
    model_reset_instance(m);
    return fmi2OK;
}

/* ---- variables ----------------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    BEGIN(fmi2GetReal, MASK_fmi2Get);
    return finish(m, model_get_float64(m, vr, nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    BEGIN(fmi2GetInteger, MASK_fmi2Get);
    return finish(m, model_get_int32(m, vr, nvr, value));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    BEGIN(fmi2GetBoolean, MASK_fmi2Get);
    if (nvr == 0) return fmi2OK;
    model_error(m, "fmi2GetBoolean: this FMU has no Boolean variables (value reference %u)", vr ? (unsigned)vr[0] : 0u);
    return finish(m, Error);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    BEGIN(fmi2GetString, MASK_fmi2Get);
    return finish(m, model_get_string(m, vr, nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    BEGIN(fmi2SetReal, MASK_fmi2Set);
    return finish(m, model_set_float64(m, vr, nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    BEGIN(fmi2SetInteger, MASK_fmi2Set);
    return finish(m, model_set_int32(m, vr, nvr, value));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    (void)value;
    BEGIN(fmi2SetBoolean, MASK_fmi2Set);
    if (nvr == 0) return fmi2OK;
    model_error(m, "fmi2SetBoolean: this FMU has no Boolean variables (value reference %u)", vr ? (unsigned)vr[0] : 0u);
    return finish(m, Error);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    BEGIN(fmi2SetString, MASK_fmi2Set);
    return finish(m, model_set_string(m, vr, nvr, value));
}

/* ---- FMU state ----------------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN(fmi2GetFMUstate, MASK_fmi2GetFMUstate);
    return finish(m, model_get_state(m, (SavedState **)FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    BEGIN(fmi2SetFMUstate, MASK_fmi2FMUstate);
    return finish(m, model_set_state(m, (const SavedState *)FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN(fmi2FreeFMUstate, MASK_fmi2FMUstate);
    if (!FMUstate) {
        model_error(m, "fmi2FreeFMUstate: NULL state pointer");
        return finish(m, Error);
    }
    Status status = model_free_state(m, (SavedState *)*FMUstate);
    if (status == OK) *FMUstate = NULL;
    return finish(m, status);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    BEGIN(fmi2SerializedFMUstateSize, MASK_fmi2FMUstate);
    if (!size || !model_owns_state(m, (const SavedState *)FMUstate)) {
        model_error(m, "fmi2SerializedFMUstateSize: NULL size or not a state of this instance");
        return finish(m, Error);
    }
    *size = model_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    BEGIN(fmi2SerializeFMUstate, MASK_fmi2FMUstate);
    return finish(m, model_serialize(m, (const SavedState *)FMUstate, (unsigned char *)serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    BEGIN(fmi2DeSerializeFMUstate, MASK_fmi2FMUstate);
    return finish(m, model_deserialize(m, (const unsigned char *)serializedState, size, (SavedState **)FMUstate));
}

/* ---- what this FMU does not provide ------------------------------------------------------------- */

static fmi2Status unsupported(fmi2Component c, const char *function, const char *why)
{
    ModelInstance *m = INSTANCE(c);
    if (!m) return fmi2Error;
    model_error(m, "%s: %s", function, why);
    return finish(m, Error);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative", "not provided (providesDirectionalDerivative is false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "not provided (canInterpolateInputs is false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "not provided (maxOutputDerivativeOrder is 0)");
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep", "no step is in progress (fmi2DoStep never returns fmi2Pending)");
}

/* ---- stepping ------------------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN(fmi2DoStep, MASK_fmi2DoStep);
    return finish(m, model_step_checked(m, currentCommunicationPoint, communicationStepSize));
}

/* doStep never returns fmi2Pending, so the asynchronous status queries have nothing to report except the
 * last successful time and whether the FMU wants to stop (never). */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s, (void)value;
    BEGIN(fmi2GetStatus, MASK_fmi2GetStatus);
    model_error(m, "fmi2GetStatus: no asynchronous step to report on");
    return finish(m, Discard);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    BEGIN(fmi2GetRealStatus, MASK_fmi2GetStatus);
    if (s != fmi2LastSuccessfulTime || !value) {
        model_error(m, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
        return finish(m, Discard);
    }
    *value = m->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s, (void)value;
    BEGIN(fmi2GetIntegerStatus, MASK_fmi2GetStatus);
    model_error(m, "fmi2GetIntegerStatus: no Integer status is defined");
    return finish(m, Discard);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    BEGIN(fmi2GetBooleanStatus, MASK_fmi2GetStatus);
    if (s != fmi2Terminated || !value) {
        model_error(m, "fmi2GetBooleanStatus: only fmi2Terminated is available");
        return finish(m, Discard);
    }
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s, (void)value;
    BEGIN(fmi2GetStringStatus, MASK_fmi2GetStatus);
    model_error(m, "fmi2GetStringStatus: no String status is defined");
    return finish(m, Discard);
}

/* ---- model exchange: not provided; the functions exist because a host may look any of them up ------- */

#define ME_ONLY "this FMU is for co-simulation only"

fmi2Status fmi2EnterEventMode(fmi2Component c) { return unsupported(c, "fmi2EnterEventMode", ME_ONLY); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *fmi2eventInfo)
{
    (void)fmi2eventInfo;
    return unsupported(c, "fmi2NewDiscreteStates", ME_ONLY);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    return unsupported(c, "fmi2EnterContinuousTimeMode", ME_ONLY);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return unsupported(c, "fmi2CompletedIntegratorStep", ME_ONLY);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    (void)time;
    return unsupported(c, "fmi2SetTime", ME_ONLY);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    (void)x, (void)nx;
    return unsupported(c, "fmi2SetContinuousStates", ME_ONLY);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    (void)derivatives, (void)nx;
    return unsupported(c, "fmi2GetDerivatives", ME_ONLY);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators, (void)ni;
    return unsupported(c, "fmi2GetEventIndicators", ME_ONLY);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    (void)x, (void)nx;
    return unsupported(c, "fmi2GetContinuousStates", ME_ONLY);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    (void)x_nominal, (void)nx;
    return unsupported(c, "fmi2GetNominalsOfContinuousStates", ME_ONLY);
}
