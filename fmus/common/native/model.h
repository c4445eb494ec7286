/*
 * model.h: the small generic model interface under the shared FMI layer.
 *
 * After the Modelica Reference-FMUs: fmi2Functions.c and fmi3Functions.c are
 * the same for every native FMU of this project and talk to a model only
 * through this header.  Per FMU there are two files of its own:
 *
 *   config.h  its variables (the generated variables.h: one field per FMI
 *             variable and the MODEL_VARIABLES table) and its hidden state
 *             (ModelHidden: filter estimates, integrators, caches);
 *   model.c   its equations: model_reset, model_exit_initialization,
 *             model_do_step.
 *
 * Everything the standard asks of an FMU (value references and types, which
 * variables may be set in which state, the state machine, FMU state copies
 * and their serialisation) is checked here once, from the table, so a model
 * cannot get it wrong.
 *
 * Real-time rules: one ModelInstance is allocated at instantiation and
 * nothing is allocated after that (FMU state copies come from a fixed pool
 * inside the instance); there is no global or static mutable state, so any
 * number of instances may live in one process; nothing does I/O except
 * through the host's logger callback.
 */
#ifndef AUV_MODEL_H
#define AUV_MODEL_H

#include <stddef.h>
#include <stdint.h>

#include "config.h"

/* Everything declared from here on is internal to the FMU's shared library: only the fmi2/fmi3
 * functions are exported, so two native FMUs loaded into one process never bind each other's code. */
#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

typedef enum { OK = 0, Warning = 1, Discard = 2, Error = 3, Fatal = 4 } Status;

/* FMI interface state (FMI 2.0 section 4.2.4, FMI 3.0 section 4.2.1), as bit flags so that a
 * function's allowed states are one mask. */
typedef enum {
    StateStartAndEnd = 1 << 0,
    StateInstantiated = 1 << 1,
    StateInitializationMode = 1 << 2,
    StateStepMode = 1 << 3, /* FMI 2.0: slaveInitialized, stepComplete */
    StateTerminated = 1 << 4,
    StateError = 1 << 5,
    StateFatal = 1 << 6
} ModelState;

typedef enum { TypeFloat64, TypeInt32, TypeString } VariableType;
typedef enum { CausalityParameter, CausalityInput, CausalityOutput, CausalityLocal } VariableCausality;
typedef enum { VariabilityFixed, VariabilityTunable, VariabilityDiscrete, VariabilityContinuous } VariableVariability;

typedef struct {
    uint32_t value_reference;
    const char *name;
    VariableType type;
    VariableCausality causality;
    VariableVariability variability;
    size_t offset; /* of the value in ModelVariables */
} VariableInfo;

/* What an FMU state copy holds: every variable and the whole hidden state, plain data, no pointers. */
typedef struct {
    ModelVariables v;
    ModelHidden h;
} ModelData;

typedef struct {
    ModelData data;
    double time;
    int state; /* ModelState */
    int in_use;
} SavedState;

#ifndef MAX_SAVED_STATES
#define MAX_SAVED_STATES 8 /* FMU state copies a host may hold at once (fmi2GetFMUstate with a NULL state) */
#endif

#define INSTANCE_NAME_CAPACITY 128
#define MESSAGE_CAPACITY 512

typedef struct ModelInstance ModelInstance;

/* The FMI layer's logger: status as Status, category one of logStatusError, logStatusWarning, logEvents. */
typedef void (*LogMessage)(ModelInstance *m, Status status, const char *category, const char *message);

struct ModelInstance {
    char instance_name[INSTANCE_NAME_CAPACITY];
    int fmi_version; /* 2 or 3 */
    int state;       /* ModelState */
    double time;     /* s, the current communication point */
    double start_time;
    int logging_on;
    LogMessage log;
    void *fmi_context; /* the FMI layer's: callbacks, component environment */
    char message[MESSAGE_CAPACITY];
    int initial_dirty; /* a parameter changed in Initialization Mode: model_calculate_initial before a get */
    ModelData data;
    ModelScratch scratch; /* model work space (config.h), not part of the FMU state */
    SavedState saved[MAX_SAVED_STATES];
};

/* ---- implemented by each FMU's model.c -------------------------------------------------------- */

/* Hidden state to its initial value (at instantiation and fmi2Reset). */
void model_reset(ModelInstance *m);

/* Check the parameters and compute everything derived from them (the design): exitInitializationMode.
 * On a refusal: log the reason (model_error) and return Error. */
Status model_exit_initialization(ModelInstance *m);

/* Outputs of causality output with initial="calculated", from the current parameters, while in
 * Initialization Mode (called by the getters after a parameter changed). */
void model_calculate_initial(ModelInstance *m);

/* Advance the hidden state over a communication step h (s) with the current inputs, and set the
 * outputs.  h is finite and > 0 and every Float64 input is finite (checked by model_step_checked). */
Status model_do_step(ModelInstance *m, double h);

/* Plausibility of a hidden state read from serialised bytes (indices in range, finite values): a host
 * may hand over any bytes, and the model must not index out of bounds with them.  1: usable. */
int model_validate_hidden(const ModelData *d);

/* ---- the generic part (model_common.c) ------------------------------------------------------- */

extern const char *const model_identifier;
extern const char *const model_instantiation_token;

/* The variable of value reference vr, or NULL (unknown). */
const VariableInfo *model_variable(uint32_t vr);
size_t model_variable_count(void);

/* FMI 3.0 only: the value reference of the independent variable "time" (s), one past the table's
 * last; getFloat64 gives the FMU's time, setting it is an Error. */
uint32_t model_time_value_reference(void);

/* Start values into m->data.v, model_reset, state Instantiated, time 0. */
void model_initialize_instance(ModelInstance *m, int fmi_version, const char *instance_name, int logging_on,
                               LogMessage log, void *fmi_context);

/* fmi2Reset / fmi3Reset: start values, model_reset, state Instantiated, time 0; the instance's name,
 * logger and the FMU state copies the host holds stay. */
void model_reset_instance(ModelInstance *m);

/* Log at status Error (category logStatusError) with the instance name in front; printf-style. */
void model_error(ModelInstance *m, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;
void model_log(ModelInstance *m, Status status, const char *category, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

/* The local Integer "fmi_status" of the pythonfmu builds (value reference 0: 0 ok, 3 error), kept so
 * that the two builds have the same variables: cleared at the start of exitInitializationMode and
 * doStep (model_step_checked does it), set to 3 by model_error. */
void model_clear_status(ModelInstance *m);

/* Is the interface in one of the states of `allowed` (a ModelState mask)?  If not: log that `function`
 * may not be called now and return 0. */
int model_allowed(ModelInstance *m, const char *function, int allowed);

/* Getters and setters by value reference: unknown references, the wrong type, setting a variable that
 * may not be set in the current state (outputs, locals; fixed parameters after initialisation) are
 * Error with a logged message and change nothing. */
Status model_get_float64(ModelInstance *m, const uint32_t vr[], size_t n, double values[]);
Status model_set_float64(ModelInstance *m, const uint32_t vr[], size_t n, const double values[]);
Status model_get_int32(ModelInstance *m, const uint32_t vr[], size_t n, int32_t values[]);
Status model_set_int32(ModelInstance *m, const uint32_t vr[], size_t n, const int32_t values[]);
Status model_get_string(ModelInstance *m, const uint32_t vr[], size_t n, const char *values[]);
Status model_set_string(ModelInstance *m, const uint32_t vr[], size_t n, const char *const values[]);

/* doStep with the standard's checks: the communication point must be the FMU's time (a jump is Error),
 * h finite and > 0, every Float64 input finite; then model_do_step, and time += h on success. */
Status model_step_checked(ModelInstance *m, double current_communication_point, double h);

/* FMU state copies from the pool of MAX_SAVED_STATES (no allocation). */
Status model_get_state(ModelInstance *m, SavedState **state);
Status model_set_state(ModelInstance *m, const SavedState *state);
Status model_free_state(ModelInstance *m, SavedState *state);
int model_owns_state(const ModelInstance *m, const SavedState *state);

/* Serialised FMU state: a fixed header (magic "AUVS", layout version, byte order mark, payload size,
 * the instantiation token), then time, interface state and the ModelData bytes.  A wrong size,
 * version, token or byte order is Error. */
size_t model_serialized_size(void);
Status model_serialize(ModelInstance *m, const SavedState *state, unsigned char *bytes, size_t size);
Status model_deserialize(ModelInstance *m, const unsigned char *bytes, size_t size, SavedState **state);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_MODEL_H */
