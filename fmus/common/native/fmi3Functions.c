/*
 * fmi3Functions.c: the FMI 3.0 Co-Simulation interface of every native FMU of the project, over the
 * generic model interface of model.h (after the Modelica Reference-FMUs' src/fmi3Functions.c, written
 * anew for this project).  Model Exchange and Scheduled Execution are not provided.
 *
 * Every function of fmi3Functions.h is defined (a host may look any of them up); the ones this FMU
 * does not support log why and return fmi3Error.  One allocation per instance (fmi3Instantiate-
 * CoSimulation; FMI 3.0 has no memory callbacks), freed by fmi3FreeInstance; no global or static
 * mutable state; no I/O except the host's logMessage callback.
 *
 * The state machine (FMI 3.0 sections 2.3 and 4.2): each function checks the interface state against
 * its mask below (model_allowed logs a refusal).
 *
 * Error handling, as read from the standard (FMI 3.0 section 2.2.3 "Status Returned by Functions" and
 * section 2.3.1 "Super State: FMU State Setable"): a call that finds illegal arguments or is not
 * allowed in the current state must return fmi3Error; after fmi3Error "the simulation cannot be
 * continued", the importer may restore an earlier FMU state with fmi3SetFMUState, otherwise it must
 * call fmi3Reset or fmi3FreeInstance; and "if any function called in super state FMU State Setable
 * returns fmi3Error, the FMU enters state Terminated", where the getters are still allowed ("retrieved
 * values should only be used for debugging purposes").  This layer therefore moves the instance to
 * StateError after every fmi3Error.  StateError is the standard's Terminated-after-an-error, kept
 * apart from a regular Terminated so that it can be told from one in messages and masks; it allows
 *   - the getters (debugging only), fmi3SetDebugLogging;
 *   - fmi3SetFMUState (restores the saved interface state: the way back into a simulation),
 *     fmi3FreeFMUState, fmi3SerializedFMUStateSize, fmi3SerializeFMUState, fmi3DeserializeFMUState;
 *   - fmi3Reset, fmi3FreeInstance.
 * One deliberate restriction against Terminated: fmi3GetFMUState is refused in StateError (a copy of a
 * failed instance is nothing to return to, and model_common.c would refuse to deserialise it).
 *
 * Logging: errors and warnings always reach the host's logMessage (when one was given); information
 * messages (category logEvents) only while logging is on (loggingOn at instantiation,
 * fmi3SetDebugLogging).  The standard's loggingOn = false would silence errors too; this project
 * wants every refusal explained, so only the information messages follow the switch.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

#include "fmi3Functions.h"

/* ---- the instance ------------------------------------------------------------------------------ */

/* The one allocation per instance: the model instance first (an fmi3Instance is a pointer to it, and
 * to this struct), then what only the FMI 3.0 layer needs.  model_initialize_instance clears only the
 * ModelInstance part, so the callbacks survive fmi3Reset. */
typedef struct {
    ModelInstance m;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message; /* may be NULL: then nothing is logged */
    int stop_time_defined;
    double stop_time; /* s */
} Instance3;

static Instance3 *layer(ModelInstance *m) { return (Instance3 *)m->fmi_context; }

/* The LogMessage of model.h: errors and warnings always, other messages while logging is on. */
static void log_to_host(ModelInstance *m, Status status, const char *category, const char *message)
{
    Instance3 *instance = layer(m);
    if (!instance || !instance->log_message) return;
    if (status < Warning && !m->logging_on) return;
    instance->log_message(instance->environment, (fmi3Status)status, category, message);
}

/* An information message, formatted only while logging is on. */
#define LOG_EVENT(m, ...)                                                          \
    do {                                                                           \
        if ((m)->logging_on) model_log((m), OK, "logEvents", __VA_ARGS__);         \
    } while (0)

/* A refusal before there is an instance (fmi3Instantiate...). */
static void log_without_instance(fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message,
                                 fmi3String instance_name, const char *message)
{
    if (!log_message) return;
    char text[MESSAGE_CAPACITY];
    snprintf(text, sizeof text, "%s: %s", instance_name && instance_name[0] ? instance_name : "(no instance name)",
             message);
    log_message(environment, fmi3Error, "logStatusError", text);
}

/* ---- state masks --------------------------------------------------------------------------------- */

#define ANY_INSTANCE_STATE (StateInstantiated | StateInitializationMode | StateStepMode | StateTerminated | StateError)

#define MASK_fmi3SetDebugLogging ANY_INSTANCE_STATE
#define MASK_fmi3EnterInitializationMode StateInstantiated
#define MASK_fmi3ExitInitializationMode StateInitializationMode
#define MASK_fmi3Terminate StateStepMode
#define MASK_fmi3Reset ANY_INSTANCE_STATE
#define MASK_fmi3DoStep StateStepMode
/* Getters: also in Instantiated (FMI 3.0 table "Instantiated": get the start values; an output that is
 * calculated then still holds its table start value) and in Error (debugging only, see above). */
#define MASK_GET ANY_INSTANCE_STATE
/* Setters: which variable may be set in which of these states is checked by model_common.c. */
#define MASK_SET (StateInstantiated | StateInitializationMode | StateStepMode)
#define MASK_fmi3GetFMUState (StateInstantiated | StateInitializationMode | StateStepMode | StateTerminated)
#define MASK_FMU_STATE ANY_INSTANCE_STATE /* set, free, serialise, deserialise */

/* ---- helpers ----------------------------------------------------------------------------------- */

/* After fmi3Error the instance is in StateError (see the top of the file). */
static fmi3Status finish(ModelInstance *m, Status status)
{
    if (status >= Error) {
        m->state = StateError;
        return fmi3Error;
    }
    return (fmi3Status)status;
}

static fmi3Status refuse(ModelInstance *m) { return finish(m, Error); }

/* The instance, or return fmi3Error (NULL instance: nothing to log with) / refuse a call in a wrong
 * state. */
#define BEGIN(function, mask)                                          \
    ModelInstance *m = (ModelInstance *)instance;                      \
    if (!m) return fmi3Error;                                          \
    if (!model_allowed(m, function, (mask))) return refuse(m)

static fmi3Status unsupported(fmi3Instance instance, const char *function, const char *why)
{
    ModelInstance *m = (ModelInstance *)instance;
    if (!m) return fmi3Error;
    model_error(m, "%s is not supported: %s", function, why);
    return refuse(m);
}

#define NOT_CO_SIMULATION "this FMU has neither Model Exchange nor Scheduled Execution"
#define NO_EVENT_MODE "this FMU has no Event Mode (hasEventMode=false)"
#define NO_CLOCKS "this FMU has no clocks"

/* The accessors of the types this FMU has no variables of: only an empty call succeeds. */
static fmi3Status no_variables(fmi3Instance instance, const char *function, int mask, const char *type,
                               size_t n_value_references, size_t n_values)
{
    BEGIN(function, mask);
    if (n_value_references == 0 && n_values == 0) return fmi3OK;
    model_error(m, "%s: this FMU has no variables of type %s", function, type);
    return refuse(m);
}

/* All variables are scalars: one value per value reference. */
static int scalar_counts(ModelInstance *m, const char *function, size_t n_value_references, size_t n_values)
{
    if (n_values == n_value_references) return 1;
    /* %lu, not %zu: the Windows C runtime of mingw-w64 builds has no %zu */
    model_error(m, "%s: nValues = %lu but nValueReferences = %lu (every variable of this FMU is a scalar)",
                function, (unsigned long)n_values, (unsigned long)n_value_references);
    return 0;
}

/* ---- common functions -------------------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    BEGIN("fmi3SetDebugLogging", MASK_fmi3SetDebugLogging);
    if (nCategories > 0 && !categories) {
        model_error(m, "fmi3SetDebugLogging: NULL categories with nCategories = %lu", (unsigned long)nCategories);
        return refuse(m);
    }
    /* Errors and warnings are logged anyway; the switch is for logEvents, on with every category
     * (nCategories == 0) or when it is named. */
    int events = loggingOn && nCategories == 0;
    Status status = OK;
    for (size_t i = 0; i < nCategories; i++) {
        const char *category = categories[i];
        if (category && strcmp(category, "logEvents") == 0) {
            events = loggingOn;
        } else if (!category || (strcmp(category, "logStatusWarning") != 0 &&
                                 strcmp(category, "logStatusError") != 0)) {
            model_log(m, Warning, "logStatusWarning",
                      "fmi3SetDebugLogging: unknown log category %s ignored (known: logEvents, logStatusWarning, "
                      "logStatusError)",
                      category ? category : "(NULL)");
            status = Warning;
        }
    }
    m->logging_on = events;
    return (fmi3Status)status;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    log_without_instance(instanceEnvironment, logMessage, instanceName,
                         "fmi3InstantiateModelExchange: co-simulation only: " NOT_CO_SIMULATION);
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    /* resourcePath: no resources; visible: no user interface; earlyReturnAllowed: doStep never returns
     * early; intermediateUpdate: never called (no intermediate variables). */
    (void)resourcePath, (void)visible, (void)earlyReturnAllowed, (void)requiredIntermediateVariables,
        (void)intermediateUpdate;
    const char *refusal = NULL;
    if (!instanceName || !instanceName[0])
        refusal = "fmi3InstantiateCoSimulation: instanceName must be a non-empty string";
    else if (!instantiationToken)
        refusal = "fmi3InstantiateCoSimulation: NULL instantiationToken";
    else if (strcmp(instantiationToken, model_instantiation_token) != 0)
        refusal = "fmi3InstantiateCoSimulation: the instantiationToken is not this binary's: the "
                  "modelDescription.xml belongs to another FMU or another version of it";
    else if (eventModeUsed)
        refusal = "fmi3InstantiateCoSimulation: eventModeUsed = true, but " NO_EVENT_MODE;
    else if (nRequiredIntermediateVariables > 0)
        refusal = "fmi3InstantiateCoSimulation: requiredIntermediateVariables given, but no variable of this "
                  "FMU has intermediateUpdate=true";
    if (refusal) {
        log_without_instance(instanceEnvironment, logMessage, instanceName, refusal);
        return NULL;
    }
    Instance3 *instance = calloc(1, sizeof *instance);
    if (!instance) {
        log_without_instance(instanceEnvironment, logMessage, instanceName,
                             "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    instance->environment = instanceEnvironment;
    instance->log_message = logMessage;
    model_initialize_instance(&instance->m, 3, instanceName, loggingOn, log_to_host, instance);
    LOG_EVENT(&instance->m, "fmi3InstantiateCoSimulation: %s, instantiation token %s", model_identifier,
              model_instantiation_token);
    return &instance->m;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn, (void)clockUpdate,
        (void)lockPreemption, (void)unlockPreemption;
    log_without_instance(instanceEnvironment, logMessage, instanceName,
                         "fmi3InstantiateScheduledExecution: co-simulation only: " NOT_CO_SIMULATION);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    if (!instance) return; /* the standard: a NULL instance is ignored */
    free(layer((ModelInstance *)instance));
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    BEGIN("fmi3EnterInitializationMode", MASK_fmi3EnterInitializationMode);
    (void)toleranceDefined, (void)tolerance; /* no error-controlled integrator inside */
    if (!isfinite(startTime)) {
        model_error(m, "fmi3EnterInitializationMode: startTime %g s is not a finite number", startTime);
        return refuse(m);
    }
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        model_error(m, "fmi3EnterInitializationMode: stopTime %.17g s must be finite and >= startTime %.17g s",
                    stopTime, startTime);
        return refuse(m);
    }
    Instance3 *fmi = layer(m);
    fmi->stop_time_defined = stopTimeDefined;
    fmi->stop_time = stopTimeDefined ? stopTime : 0.0;
    m->time = m->start_time = startTime;
    m->state = StateInitializationMode;
    m->initial_dirty = 1;
    LOG_EVENT(m, "fmi3EnterInitializationMode: startTime %.17g s", startTime);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    BEGIN("fmi3ExitInitializationMode", MASK_fmi3ExitInitializationMode);
    model_clear_status(m);
    Status status = model_exit_initialization(m);
    if (status <= Warning) {
        m->state = StateStepMode;
        m->initial_dirty = 0;
        LOG_EVENT(m, "fmi3ExitInitializationMode: Step Mode at t = %.17g s", m->time);
    }
    return finish(m, status);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterEventMode", NO_EVENT_MODE);
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    BEGIN("fmi3Terminate", MASK_fmi3Terminate);
    m->state = StateTerminated;
    LOG_EVENT(m, "fmi3Terminate at t = %.17g s", m->time);
    return fmi3OK;
}

/* Back to Instantiated with the start values, as after fmi3InstantiateCoSimulation; the callbacks, the
 * instance name, the logging switch and the FMU state copies the host holds stay (model_reset_instance),
 * so a state taken before the reset can still be restored or freed. */
fmi3Status fmi3Reset(fmi3Instance instance)
{
    BEGIN("fmi3Reset", MASK_fmi3Reset);
    Instance3 *fmi = layer(m);
    model_reset_instance(m);
    fmi->stop_time_defined = 0;
    fmi->stop_time = 0.0;
    LOG_EVENT(m, "fmi3Reset");
    return fmi3OK;
}

/* ---- getting and setting variable values ------------------------------------------------------ */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    BEGIN("fmi3GetFloat64", MASK_GET);
    if (!scalar_counts(m, "fmi3GetFloat64", nValueReferences, nValues)) return refuse(m);
    return finish(m, model_get_float64(m, valueReferences, nValueReferences, values));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    BEGIN("fmi3SetFloat64", MASK_SET);
    if (!scalar_counts(m, "fmi3SetFloat64", nValueReferences, nValues)) return refuse(m);
    return finish(m, model_set_float64(m, valueReferences, nValueReferences, values));
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues)
{
    BEGIN("fmi3GetInt32", MASK_GET);
    if (!scalar_counts(m, "fmi3GetInt32", nValueReferences, nValues)) return refuse(m);
    return finish(m, model_get_int32(m, valueReferences, nValueReferences, values));
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues)
{
    BEGIN("fmi3SetInt32", MASK_SET);
    if (!scalar_counts(m, "fmi3SetInt32", nValueReferences, nValues)) return refuse(m);
    return finish(m, model_set_int32(m, valueReferences, nValueReferences, values));
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         fmi3String values[], size_t nValues)
{
    BEGIN("fmi3GetString", MASK_GET);
    if (!scalar_counts(m, "fmi3GetString", nValueReferences, nValues)) return refuse(m);
    return finish(m, model_get_string(m, valueReferences, nValueReferences, values));
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const fmi3String values[], size_t nValues)
{
    BEGIN("fmi3SetString", MASK_SET);
    if (!scalar_counts(m, "fmi3SetString", nValueReferences, nValues)) return refuse(m);
    return finish(m, model_set_string(m, valueReferences, nValueReferences, values));
}

/* The types without variables in this FMU. */
#define NO_VARIABLES_OF_TYPE(T)                                                                              \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],                 \
                          size_t nValueReferences, fmi3##T values[], size_t nValues)                         \
    {                                                                                                        \
        (void)valueReferences, (void)values;                                                                 \
        return no_variables(instance, "fmi3Get" #T, MASK_GET, #T, nValueReferences, nValues);                \
    }                                                                                                        \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],                 \
                          size_t nValueReferences, const fmi3##T values[], size_t nValues)                   \
    {                                                                                                        \
        (void)valueReferences, (void)values;                                                                 \
        return no_variables(instance, "fmi3Set" #T, MASK_SET, #T, nValueReferences, nValues);                \
    }

NO_VARIABLES_OF_TYPE(Float32)
NO_VARIABLES_OF_TYPE(Int8)
NO_VARIABLES_OF_TYPE(UInt8)
NO_VARIABLES_OF_TYPE(Int16)
NO_VARIABLES_OF_TYPE(UInt16)
NO_VARIABLES_OF_TYPE(UInt32)
NO_VARIABLES_OF_TYPE(Int64)
NO_VARIABLES_OF_TYPE(UInt64)
NO_VARIABLES_OF_TYPE(Boolean)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)valueReferences, (void)valueSizes, (void)values;
    return no_variables(instance, "fmi3GetBinary", MASK_GET, "Binary", nValueReferences, nValues);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    (void)valueReferences, (void)valueSizes, (void)values;
    return no_variables(instance, "fmi3SetBinary", MASK_SET, "Binary", nValueReferences, nValues);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[])
{
    (void)valueReferences, (void)values;
    return no_variables(instance, "fmi3GetClock", MASK_GET, "Clock", nValueReferences, 0);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[])
{
    (void)valueReferences, (void)values;
    return no_variables(instance, "fmi3SetClock", MASK_SET, "Clock", nValueReferences, 0);
}

/* ---- variable dependencies --------------------------------------------------------------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference, (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies",
                       "the dependencies are declared in modelDescription.xml (ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents,
        (void)dependencyKinds, (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies",
                       "the dependencies are declared in modelDescription.xml (ModelStructure)");
}

/* ---- FMU state: a handle is a SavedState * of the instance's pool ------------------------------ */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    BEGIN("fmi3GetFMUState", MASK_fmi3GetFMUState);
    if (!FMUState) {
        model_error(m, "fmi3GetFMUState: NULL FMUState pointer");
        return refuse(m);
    }
    SavedState *state = (SavedState *)*FMUState; /* NULL: a new copy; else the copy to overwrite */
    Status status = model_get_state(m, &state);
    if (status <= Warning) *FMUState = state;
    return finish(m, status);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    BEGIN("fmi3SetFMUState", MASK_FMU_STATE);
    Status status = model_set_state(m, (const SavedState *)FMUState);
    if (status <= Warning) {
        /* a copy taken in Initialization Mode may hold outputs older than its parameters */
        if (m->state == StateInitializationMode) m->initial_dirty = 1;
        LOG_EVENT(m, "fmi3SetFMUState: t = %.17g s", m->time);
    }
    return finish(m, status);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    BEGIN("fmi3FreeFMUState", MASK_FMU_STATE);
    if (!FMUState) return fmi3OK; /* nothing to free */
    Status status = model_free_state(m, (SavedState *)*FMUState);
    if (status <= Warning) *FMUState = NULL;
    return finish(m, status);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    BEGIN("fmi3SerializedFMUStateSize", MASK_FMU_STATE);
    if (!size) {
        model_error(m, "fmi3SerializedFMUStateSize: NULL size pointer");
        return refuse(m);
    }
    if (!model_owns_state(m, (const SavedState *)FMUState)) {
        model_error(m, "fmi3SerializedFMUStateSize: not a state of this instance (or already freed)");
        return refuse(m);
    }
    *size = model_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    BEGIN("fmi3SerializeFMUState", MASK_FMU_STATE);
    return finish(m, model_serialize(m, (const SavedState *)FMUState, serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    BEGIN("fmi3DeserializeFMUState", MASK_FMU_STATE);
    if (!FMUState) {
        model_error(m, "fmi3DeserializeFMUState: NULL FMUState pointer");
        return refuse(m);
    }
    SavedState *state = (SavedState *)*FMUState;
    Status status = model_deserialize(m, serializedState, size, &state);
    if (status <= Warning) *FMUState = state;
    return finish(m, status);
}

/* ---- partial derivatives, configuration mode, clocks: not supported ---------------------------- */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity,
        (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative",
                       "no partial derivatives (providesDirectionalDerivatives=false)");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity,
        (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative",
                       "no partial derivatives (providesAdjointDerivatives=false)");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3ExitConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals, (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions, (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EvaluateDiscreteStates", NO_CLOCKS);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate, (void)terminateSimulation, (void)nominalsOfContinuousStatesChanged,
        (void)valuesOfContinuousStatesChanged, (void)nextEventTimeDefined, (void)nextEventTime;
    return unsupported(instance, "fmi3UpdateDiscreteStates", NO_EVENT_MODE);
}

/* ---- Model Exchange: not supported ------------------------------------------------------------ */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterContinuousTimeMode", NOT_CO_SIMULATION);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return unsupported(instance, "fmi3CompletedIntegratorStep", NOT_CO_SIMULATION);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    return unsupported(instance, "fmi3SetTime", NOT_CO_SIMULATION);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    return unsupported(instance, "fmi3SetContinuousStates", NOT_CO_SIMULATION);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    (void)derivatives, (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStateDerivatives", NOT_CO_SIMULATION);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    (void)eventIndicators, (void)nEventIndicators;
    return unsupported(instance, "fmi3GetEventIndicators", NOT_CO_SIMULATION);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStates", NOT_CO_SIMULATION);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates)
{
    (void)nominals, (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNominalsOfContinuousStates", NOT_CO_SIMULATION);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators", NOT_CO_SIMULATION);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates", NOT_CO_SIMULATION);
}

/* ---- Co-Simulation -------------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return unsupported(instance, "fmi3EnterStepMode", NO_EVENT_MODE " (Step Mode follows fmi3ExitInitializationMode)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives", "no output derivatives (maxOutputDerivativeOrder=0)");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    BEGIN("fmi3DoStep", MASK_fmi3DoStep);
    (void)noSetFMUStatePriorToCurrentPoint; /* the FMU state copies cost nothing to keep */
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        model_error(m, "fmi3DoStep: NULL eventHandlingNeeded, terminateSimulation, earlyReturn or "
                       "lastSuccessfulTime");
        return refuse(m);
    }
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = m->time;
    /* The standard (fmi3EnterInitializationMode): computing past a defined stopTime is fmi3Error.  The
     * tolerance is model_step_checked's. */
    const Instance3 *fmi = layer(m);
    double end = currentCommunicationPoint + communicationStepSize;
    if (fmi->stop_time_defined && isfinite(end) && end > fmi->stop_time + 1e-9 * fmax(1.0, fabs(fmi->stop_time))) {
        model_error(m, "fmi3DoStep: the step would end at %.17g s, past stopTime %.17g s", end, fmi->stop_time);
        return refuse(m);
    }
    Status status = model_step_checked(m, currentCommunicationPoint, communicationStepSize);
    *lastSuccessfulTime = m->time;
    return finish(m, status);
}

/* ---- Scheduled Execution: not supported ------------------------------------------------------ */

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition", NOT_CO_SIMULATION);
}
