/*
 * model_common.c: what every native FMU of the project does the same way, from its variable table
 * (config.h / the generated variables.h): variable access by value reference with the standard's
 * checks, the doStep checks, FMU state copies from a fixed pool and their serialisation.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stddef.h>
#include <string.h>

#include "model.h"

#define VARIABLE_INFO(name, vr, type, causality, variability, start) \
    {vr, #name, Type##type, Causality##causality, Variability##variability, offsetof(ModelVariables, name)},

static const VariableInfo variable_table[] = {MODEL_VARIABLES(VARIABLE_INFO)};

#define VARIABLE_COUNT (sizeof variable_table / sizeof variable_table[0])

/* The Float64 inputs alone (offset, name), which model_step_checked checks at every step: walking the
 * whole table for them (a hundred parameters) was a tenth of a native step.  Expanded from the same
 * table: a row becomes an entry only for causality Input and type Float64. */
typedef struct {
    size_t offset;
    const char *name;
} InputInfo;

#define INPUT_ROW(name, vr, type, causality, variability, start) INPUT_ROW_##causality##_##type(name)
#define INPUT_ROW_Input_Float64(name) {offsetof(ModelVariables, name), #name},
#define INPUT_ROW_Input_Int32(name)
#define INPUT_ROW_Input_String(name)
#define INPUT_ROW_Parameter_Float64(name)
#define INPUT_ROW_Parameter_Int32(name)
#define INPUT_ROW_Parameter_String(name)
#define INPUT_ROW_Output_Float64(name)
#define INPUT_ROW_Output_Int32(name)
#define INPUT_ROW_Output_String(name)
#define INPUT_ROW_Local_Float64(name)
#define INPUT_ROW_Local_Int32(name)
#define INPUT_ROW_Local_String(name)

static const InputInfo float64_inputs[] = {MODEL_VARIABLES(INPUT_ROW){0, NULL}}; /* NULL-named end */

const char *const model_identifier = MODEL_IDENTIFIER;
const char *const model_instantiation_token = INSTANTIATION_TOKEN;

const VariableInfo *model_variable(uint32_t vr)
{
    /* The generator numbers the variables 0, 1, 2, ... in table order. */
    if (vr >= VARIABLE_COUNT || variable_table[vr].value_reference != vr) return NULL;
    return &variable_table[vr];
}

size_t model_variable_count(void) { return VARIABLE_COUNT; }

static void copy_string(char *dest, size_t capacity, const char *src)
{
    size_t n = strlen(src);
    if (n >= capacity) n = capacity - 1;
    memcpy(dest, src, n);
    dest[n] = '\0';
}

#define START_Float64(field, start) field = (start);
#define START_Int32(field, start) field = (start);
#define START_String(field, start) copy_string(field, sizeof field, start);
#define SET_START(name, vr, type, causality, variability, start) START_##type(v->name, start)

static void set_start_values(ModelVariables *v)
{
    memset(v, 0, sizeof *v);
    MODEL_VARIABLES(SET_START)
}

void model_initialize_instance(ModelInstance *m, int fmi_version, const char *instance_name, int logging_on,
                               LogMessage log, void *fmi_context)
{
    /* The memory comes zeroed: calloc in the FMI 3.0 layer, the host's allocateMemory in the FMI 2.0 one
     * (calloc's semantics, FMI 2.0 section 2.1.5).  So only the interface fields are cleared here, not the
     * model data: a plant instance holds megabytes of CSV-floor table and FMU-state slots, and clearing
     * them touched every page (0.4 ms at fmi2Instantiate, 0.2 ms more at fmi2FreeInstance, per instance). */
    memset(m, 0, offsetof(ModelInstance, data));
    copy_string(m->instance_name, sizeof m->instance_name, instance_name ? instance_name : "");
    m->fmi_version = fmi_version;
    m->logging_on = logging_on;
    m->log = log;
    m->fmi_context = fmi_context;
    m->state = StateInstantiated;
    m->initial_dirty = 1;
    set_start_values(&m->data.v);
    model_reset(m);
}

void model_reset_instance(ModelInstance *m)
{
    /* everything but who the instance is, its logger and the FMU state copies the host holds */
    m->state = StateInstantiated;
    m->time = m->start_time = 0.0;
    m->initial_dirty = 1;
    set_start_values(&m->data.v);
    model_reset(m);
}

static void vlog(ModelInstance *m, Status status, const char *category, const char *format, va_list args)
{
    int n = snprintf(m->message, sizeof m->message, "%s: ", m->instance_name);
    if (n < 0 || (size_t)n >= sizeof m->message) n = 0;
    vsnprintf(m->message + n, sizeof m->message - (size_t)n, format, args);
    if (m->log) m->log(m, status, category, m->message);
}

#ifdef MODEL_STATUS_VARIABLE
#define SET_STATUS(m, value) ((m)->data.v.MODEL_STATUS_VARIABLE = (value))
#else
#define SET_STATUS(m, value) ((void)(m), (void)(value))
#endif

void model_clear_status(ModelInstance *m) { SET_STATUS(m, 0); }

void model_error(ModelInstance *m, const char *format, ...)
{
    SET_STATUS(m, 3);
    va_list args;
    va_start(args, format);
    vlog(m, Error, "logStatusError", format, args);
    va_end(args);
}

void model_log(ModelInstance *m, Status status, const char *category, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vlog(m, status, category, format, args);
    va_end(args);
}

static const char *state_name(int state)
{
    switch (state) {
    case StateStartAndEnd: return "start and end";
    case StateInstantiated: return "Instantiated";
    case StateInitializationMode: return "Initialization Mode";
    case StateStepMode: return "Step Mode";
    case StateTerminated: return "Terminated";
    case StateError: return "Error";
    case StateFatal: return "Fatal";
    default: return "unknown";
    }
}

int model_allowed(ModelInstance *m, const char *function, int allowed)
{
    if (m->state & allowed) return 1;
    model_error(m, "%s may not be called in state %s", function, state_name(m->state));
    return 0;
}

/* ---- variable access ---------------------------------------------------------------------------- */

/* The standard's names for the type and its accessors, so that messages speak the host's FMI version. */
static const char *type_name(const ModelInstance *m, VariableType type)
{
    static const char *const fmi2[] = {"Real", "Integer", "String"};
    static const char *const fmi3[] = {"Float64", "Int32", "String"};
    return (m->fmi_version == 2 ? fmi2 : fmi3)[type];
}

static const char *accessor_name(const ModelInstance *m, int set, VariableType type)
{
    static const char *const fmi2[2][3] = {{"fmi2GetReal", "fmi2GetInteger", "fmi2GetString"},
                                           {"fmi2SetReal", "fmi2SetInteger", "fmi2SetString"}};
    static const char *const fmi3[2][3] = {{"fmi3GetFloat64", "fmi3GetInt32", "fmi3GetString"},
                                           {"fmi3SetFloat64", "fmi3SetInt32", "fmi3SetString"}};
    return (m->fmi_version == 2 ? fmi2 : fmi3)[set][type];
}

static const VariableInfo *lookup(ModelInstance *m, uint32_t vr, VariableType type, const char *function)
{
    const VariableInfo *info = model_variable(vr);
    if (!info) {
        model_error(m, "%s: unknown value reference %u", function, (unsigned)vr);
        return NULL;
    }
    if (info->type != type) {
        model_error(m, "%s: variable %s (value reference %u) is of type %s", function, info->name, (unsigned)vr,
                    type_name(m, info->type));
        return NULL;
    }
    return info;
}

/* May this variable be set now?  FMI 2.0 table 4.2.4 / FMI 3.0 section 2.2.x: outputs and locals never;
 * fixed parameters before the end of initialisation; tunable parameters and inputs also in Step Mode. */
static int settable(ModelInstance *m, const VariableInfo *info, const char *function)
{
    if (info->causality == CausalityOutput || info->causality == CausalityLocal) {
        model_error(m, "%s: variable %s is %s and cannot be set", function, info->name,
                    info->causality == CausalityOutput ? "an output" : "a local variable");
        return 0;
    }
    int allowed = StateInstantiated | StateInitializationMode;
    if (info->causality == CausalityInput || info->variability == VariabilityTunable) allowed |= StateStepMode;
    if (!(m->state & allowed)) {
        model_error(m, "%s: %s %s cannot be set in state %s", function,
                    info->causality == CausalityInput ? "input" : "fixed parameter", info->name,
                    state_name(m->state));
        return 0;
    }
    return 1;
}

static void *field(ModelInstance *m, const VariableInfo *info) { return (char *)&m->data.v + info->offset; }

static void refresh_calculated(ModelInstance *m)
{
    if (m->state == StateInitializationMode && m->initial_dirty) {
        model_calculate_initial(m);
        m->initial_dirty = 0;
    }
}

/* FMI 3.0 asks for exactly one independent variable: "time" gets the value reference after the table's. */
uint32_t model_time_value_reference(void) { return (uint32_t)VARIABLE_COUNT; }

Status model_get_float64(ModelInstance *m, const uint32_t vr[], size_t n, double values[])
{
    if (n > 0 && (!vr || !values)) {
        model_error(m, "%s: NULL value reference or value array", accessor_name(m, 0, TypeFloat64));
        return Error;
    }
    refresh_calculated(m);
    for (size_t i = 0; i < n; i++) {
        if (m->fmi_version == 3 && vr[i] == model_time_value_reference()) {
            values[i] = m->time;
            continue;
        }
        const VariableInfo *info = lookup(m, vr[i], TypeFloat64, accessor_name(m, 0, TypeFloat64));
        if (!info) return Error;
        values[i] = *(const double *)field(m, info);
    }
    return OK;
}

Status model_get_int32(ModelInstance *m, const uint32_t vr[], size_t n, int32_t values[])
{
    if (n > 0 && (!vr || !values)) {
        model_error(m, "%s: NULL value reference or value array", accessor_name(m, 0, TypeInt32));
        return Error;
    }
    refresh_calculated(m);
    for (size_t i = 0; i < n; i++) {
        const VariableInfo *info = lookup(m, vr[i], TypeInt32, accessor_name(m, 0, TypeInt32));
        if (!info) return Error;
        values[i] = *(const int32_t *)field(m, info);
    }
    return OK;
}

Status model_get_string(ModelInstance *m, const uint32_t vr[], size_t n, const char *values[])
{
    if (n > 0 && (!vr || !values)) {
        model_error(m, "%s: NULL value reference or value array", accessor_name(m, 0, TypeString));
        return Error;
    }
    for (size_t i = 0; i < n; i++) {
        const VariableInfo *info = lookup(m, vr[i], TypeString, accessor_name(m, 0, TypeString));
        if (!info) return Error;
        values[i] = (const char *)field(m, info);
    }
    return OK;
}

/* The setters check every reference before storing any value: a refused call changes nothing. */
Status model_set_float64(ModelInstance *m, const uint32_t vr[], size_t n, const double values[])
{
    const char *function = accessor_name(m, 1, TypeFloat64);
    if (n > 0 && (!vr || !values)) {
        model_error(m, "%s: NULL value reference or value array", function);
        return Error;
    }
    for (size_t i = 0; i < n; i++) {
        if (m->fmi_version == 3 && vr[i] == model_time_value_reference()) {
            model_error(m, "%s: time is the independent variable and cannot be set", function);
            return Error;
        }
        const VariableInfo *info = lookup(m, vr[i], TypeFloat64, function);
        if (!info || !settable(m, info, function)) return Error;
    }
    for (size_t i = 0; i < n; i++) {
        const VariableInfo *info = model_variable(vr[i]);
        *(double *)field(m, info) = values[i];
        if (info->causality == CausalityParameter) m->initial_dirty = 1;
    }
    return OK;
}

Status model_set_int32(ModelInstance *m, const uint32_t vr[], size_t n, const int32_t values[])
{
    const char *function = accessor_name(m, 1, TypeInt32);
    if (n > 0 && (!vr || !values)) {
        model_error(m, "%s: NULL value reference or value array", function);
        return Error;
    }
    for (size_t i = 0; i < n; i++) {
        const VariableInfo *info = lookup(m, vr[i], TypeInt32, function);
        if (!info || !settable(m, info, function)) return Error;
    }
    for (size_t i = 0; i < n; i++) {
        const VariableInfo *info = model_variable(vr[i]);
        *(int32_t *)field(m, info) = values[i];
        if (info->causality == CausalityParameter) m->initial_dirty = 1;
    }
    return OK;
}

Status model_set_string(ModelInstance *m, const uint32_t vr[], size_t n, const char *const values[])
{
    const char *function = accessor_name(m, 1, TypeString);
    if (n > 0 && (!vr || !values)) {
        model_error(m, "%s: NULL value reference or value array", function);
        return Error;
    }
    for (size_t i = 0; i < n; i++) {
        const VariableInfo *info = lookup(m, vr[i], TypeString, function);
        if (!info || !settable(m, info, function)) return Error;
        if (!values[i]) {
            model_error(m, "%s: NULL string for %s", function, info->name);
            return Error;
        }
        if (strlen(values[i]) >= STRING_CAPACITY) {
            model_error(m, "%s: value of %s is %lu characters long; at most %d are allowed", function, info->name,
                        (unsigned long)strlen(values[i]), STRING_CAPACITY - 1);
            return Error;
        }
    }
    for (size_t i = 0; i < n; i++) {
        const VariableInfo *info = model_variable(vr[i]);
        copy_string((char *)field(m, info), STRING_CAPACITY, values[i]);
        m->initial_dirty = 1;
    }
    return OK;
}

/* ---- doStep ------------------------------------------------------------------------------------- */

#define DO_STEP_NAME(m) ((m)->fmi_version == 2 ? "fmi2DoStep" : "fmi3DoStep")

Status model_step_checked(ModelInstance *m, double current_communication_point, double h)
{
    model_clear_status(m);
    if (!(isfinite(h) && h > 0.0)) {
        model_error(m, "%s: communication step %.17g s must be finite and > 0", DO_STEP_NAME(m), h);
        return Error;
    }
    /* The host must continue where the last step ended (FMI 2.0 section 4.2.2): a jump is refused.  The
     * tolerance covers a host that counts time as k h while this FMU adds the steps up. */
    double tolerance = 1e-9 * fmax(1.0, fabs(m->time));
    if (!isfinite(current_communication_point) || fabs(current_communication_point - m->time) > tolerance) {
        model_error(m, "%s: communication point %.17g s is not the FMU's time %.17g s", DO_STEP_NAME(m),
                    current_communication_point, m->time);
        return Error;
    }
    if (!isfinite(current_communication_point + h)) {
        model_error(m, "%s: communication step %.17g s from %.17g s ends past the largest finite time",
                    DO_STEP_NAME(m), h, current_communication_point);
        return Error;
    }
    for (const InputInfo *input = float64_inputs; input->name; input++) {
        double value = *(const double *)((const char *)&m->data.v + input->offset);
        if (!isfinite(value)) {
            model_error(m, "input %s=%g is not a finite number", input->name, value);
            return Error;
        }
    }
    Status status = model_do_step(m, h);
    if (status <= Warning) m->time = current_communication_point + h;
    return status;
}

/* ---- FMU state ---------------------------------------------------------------------------------- */

#define GETFMUSTATE_NAME(m) ((m)->fmi_version == 2 ? "fmi2GetFMUstate" : "fmi3GetFMUState")
#define SETFMUSTATE_NAME(m) ((m)->fmi_version == 2 ? "fmi2SetFMUstate" : "fmi3SetFMUState")
#define FREEFMUSTATE_NAME(m) ((m)->fmi_version == 2 ? "fmi2FreeFMUstate" : "fmi3FreeFMUState")
#define SERIALIZEFMUSTATE_NAME(m) ((m)->fmi_version == 2 ? "fmi2SerializeFMUstate" : "fmi3SerializeFMUState")
#define DESERIALIZEFMUSTATE_NAME(m) ((m)->fmi_version == 2 ? "fmi2DeSerializeFMUstate" : "fmi3DeserializeFMUState")

Status model_get_state(ModelInstance *m, SavedState **state)
{
    if (!state) {
        model_error(m, "%s: NULL state pointer", GETFMUSTATE_NAME(m));
        return Error;
    }
    SavedState *slot = *state;
    if (slot) {
        if (!model_owns_state(m, slot)) {
            model_error(m, "%s: the state was not made by this instance", GETFMUSTATE_NAME(m));
            return Error;
        }
    } else {
        for (int i = 0; i < MAX_SAVED_STATES && !slot; i++)
            if (!m->saved[i].in_use) slot = &m->saved[i];
        if (!slot) {
            model_error(m, "%s: all %d FMU state copies are in use; free one first", GETFMUSTATE_NAME(m), MAX_SAVED_STATES);
            return Error;
        }
    }
    slot->data = m->data;
    slot->time = m->time;
    slot->state = m->state;
    slot->in_use = 1;
    *state = slot;
    return OK;
}

int model_owns_state(const ModelInstance *m, const SavedState *state)
{
    for (int i = 0; i < MAX_SAVED_STATES; i++)
        if (state == &m->saved[i]) return m->saved[i].in_use;
    return 0;
}

Status model_set_state(ModelInstance *m, const SavedState *state)
{
    if (!state || !model_owns_state(m, state)) {
        model_error(m, "%s: not a state of this instance (or already freed)", SETFMUSTATE_NAME(m));
        return Error;
    }
    m->data = state->data;
    m->time = state->time;
    m->state = state->state;
    return OK;
}

Status model_free_state(ModelInstance *m, SavedState *state)
{
    if (!state) return OK; /* freeing NULL is allowed */
    if (!model_owns_state(m, state)) {
        model_error(m, "%s: not a state of this instance (or already freed)", FREEFMUSTATE_NAME(m));
        return Error;
    }
    state->in_use = 0;
    return OK;
}

/* Serialised layout, all fields in the host's byte order (a state is restored by the same binary):
 *   0  char[4]  magic "AUVS"
 *   4  uint32   layout version MODEL_STATE_VERSION (config.h)
 *   8  uint32   byte-order mark 0x01020304
 *  12  uint32   payload size in bytes (sizeof ModelData)
 *  16  char[64] instantiation token, NUL padded
 *  80  double   time
 *  88  int32    interface state
 *  92  int32    zero
 *  96  ModelData bytes
 */
#define HEADER_SIZE 96u
#define TOKEN_FIELD 64u

size_t model_serialized_size(void) { return HEADER_SIZE + sizeof(ModelData); }

Status model_serialize(ModelInstance *m, const SavedState *state, unsigned char *bytes, size_t size)
{
    if (!state || !model_owns_state(m, state)) {
        model_error(m, "%s: not a state of this instance", SERIALIZEFMUSTATE_NAME(m));
        return Error;
    }
    if (!bytes || size != model_serialized_size()) {
        model_error(m, "%s: buffer of %lu bytes, the state needs %lu", SERIALIZEFMUSTATE_NAME(m), (unsigned long)size,
                    (unsigned long)model_serialized_size());
        return Error;
    }
    uint32_t header[3] = {MODEL_STATE_VERSION, 0x01020304u, (uint32_t)sizeof(ModelData)};
    int32_t kind[2] = {state->state, 0};
    memset(bytes, 0, HEADER_SIZE);
    memcpy(bytes, "AUVS", 4);
    memcpy(bytes + 4, header, sizeof header);
    strncpy((char *)bytes + 16, INSTANTIATION_TOKEN, TOKEN_FIELD - 1);
    memcpy(bytes + 80, &state->time, sizeof(double));
    memcpy(bytes + 88, kind, sizeof kind);
    memcpy(bytes + HEADER_SIZE, &state->data, sizeof(ModelData));
    return OK;
}

Status model_deserialize(ModelInstance *m, const unsigned char *bytes, size_t size, SavedState **state)
{
    if (!bytes || !state) {
        model_error(m, "%s: NULL bytes or state pointer", DESERIALIZEFMUSTATE_NAME(m));
        return Error;
    }
    if (size != model_serialized_size()) {
        model_error(m, "%s: %lu bytes given, a state of this FMU is %lu bytes", DESERIALIZEFMUSTATE_NAME(m), (unsigned long)size,
                    (unsigned long)model_serialized_size());
        return Error;
    }
    uint32_t header[3];
    memcpy(header, bytes + 4, sizeof header);
    char token[TOKEN_FIELD];
    memcpy(token, bytes + 16, TOKEN_FIELD);
    token[TOKEN_FIELD - 1] = '\0';
    if (memcmp(bytes, "AUVS", 4) != 0 || header[1] != 0x01020304u) {
        model_error(m, "%s: not a serialised state of this FMU (bad magic or byte order)", DESERIALIZEFMUSTATE_NAME(m));
        return Error;
    }
    if (header[0] != MODEL_STATE_VERSION || header[2] != sizeof(ModelData)) {
        model_error(m, "%s: state layout version %u (%u bytes), this FMU has version %u (%lu bytes)", DESERIALIZEFMUSTATE_NAME(m),
                    (unsigned)header[0], (unsigned)header[2], (unsigned)MODEL_STATE_VERSION,
                    (unsigned long)sizeof(ModelData));
        return Error;
    }
    if (strcmp(token, INSTANTIATION_TOKEN) != 0) {
        model_error(m, "%s: the state is of another FMU (token %s)", DESERIALIZEFMUSTATE_NAME(m), token);
        return Error;
    }
    double time;
    int32_t kind[2];
    memcpy(&time, bytes + 80, sizeof time);
    memcpy(kind, bytes + 88, sizeof kind);
    int known = StateInstantiated | StateInitializationMode | StateStepMode | StateTerminated;
    if (!isfinite(time) || !(kind[0] & known) || (kind[0] & (kind[0] - 1)) != 0) {
        model_error(m, "%s: corrupt state (time %g, interface state %d)", DESERIALIZEFMUSTATE_NAME(m), time, (int)kind[0]);
        return Error;
    }
    SavedState *slot = *state;
    if (slot && !model_owns_state(m, slot)) {
        model_error(m, "%s: the state to overwrite was not made by this instance", DESERIALIZEFMUSTATE_NAME(m));
        return Error;
    }
    if (!slot) {
        for (int i = 0; i < MAX_SAVED_STATES && !slot; i++)
            if (!m->saved[i].in_use) slot = &m->saved[i];
        if (!slot) {
            model_error(m, "%s: all %d FMU state copies are in use; free one first", DESERIALIZEFMUSTATE_NAME(m), MAX_SAVED_STATES);
            return Error;
        }
    }
    memcpy(&slot->data, bytes + HEADER_SIZE, sizeof(ModelData));
    /* strings must stay terminated whatever the bytes said */
    for (size_t i = 0; i < VARIABLE_COUNT; i++)
        if (variable_table[i].type == TypeString)
            ((char *)&slot->data.v + variable_table[i].offset)[STRING_CAPACITY - 1] = '\0';
    if (!model_validate_hidden(&slot->data)) {
        model_error(m, "%s: corrupt state (the hidden state fails its checks)", DESERIALIZEFMUSTATE_NAME(m));
        return Error;
    }
    slot->time = time;
    slot->state = kind[0];
    slot->in_use = 1;
    *state = slot;
    return OK;
}
