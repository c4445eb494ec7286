/*
 * strict_shim.h: the FMI 2.0 front of one pythonfmu FMU (included by status_shim.c with -DSTRICT_SHIM).
 *
 * The host's fmi2Component is a Shim, which holds pythonfmu's component, the host's callbacks (for the
 * shim's own messages), the interface state of FMI 2.0 section 4.2.4 and the FMU's time, and the FMU
 * states it handed out.  Every function checks, in this order: the instance, that it may be called in
 * the current state (the MASK_ constants, as fmus/common/native/fmi2Functions.c), its arguments (value
 * references against the generated table of shim_variables.h, the doStep time, the serialised state's
 * header), and only then forwards to pythonfmu.  A refusal logs one message (status fmi2Error,
 * category logStatusError, the instance name first) and moves the instance to the Error state.
 *
 * pythonfmu 0.7 cannot return fmi2Error itself; the slave flags it in value reference 0 and checked()
 * (status_shim.c) turns the flag into fmi2Error, as without STRICT_SHIM.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>

typedef enum { SHIM_REAL, SHIM_INTEGER, SHIM_BOOLEAN, SHIM_STRING } ShimType;
typedef enum { SHIM_PARAMETER, SHIM_CALCULATED_PARAMETER, SHIM_INPUT, SHIM_OUTPUT, SHIM_LOCAL, SHIM_INDEPENDENT } ShimCausality;
typedef enum { SHIM_CONSTANT, SHIM_FIXED, SHIM_TUNABLE, SHIM_DISCRETE, SHIM_CONTINUOUS } ShimVariability;

typedef struct {
    fmi2ValueReference vr;
    const char* name;
    ShimType type;
    ShimCausality causality;
    ShimVariability variability;
} ShimVariable;

/* generated from the FMU's model description: SHIM_GUID, SHIM_MODEL_IDENTIFIER, shim_variables[] */
#include "shim_variables.h"

#define SHIM_VARIABLE_COUNT (sizeof shim_variables / sizeof shim_variables[0])

/* FMI 2.0 interface states as bits, so that a function's allowed states are one mask. */
enum {
    StateInstantiated = 1 << 1,
    StateInitializationMode = 1 << 2,
    StateStepMode = 1 << 3,
    StateTerminated = 1 << 4,
    StateError = 1 << 5,
    StateFatal = 1 << 6
};
#define ANY_INSTANCE (StateInstantiated | StateInitializationMode | StateStepMode | StateTerminated | StateError)
#define MASK_GET (StateInitializationMode | StateStepMode | StateTerminated | StateError)
#define MASK_SET (StateInstantiated | StateInitializationMode | StateStepMode)
#define MASK_GET_FMU_STATE (StateInstantiated | StateInitializationMode | StateStepMode | StateTerminated)
#define MASK_STATUS (StateStepMode | StateTerminated)

/* Serialised state header, the adapter's STATE_HEADER (fmus/common/auv_fmu_adapter.py): "<8sIIQ48sIid". */
#define STATE_HEADER_SIZE 88
#define STATE_FORMAT_VERSION 1u
#define STATE_BYTE_ORDER 0x01020304u
#define MAX_HELD_STATES 256

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    fmi2FMUstate state;
    int phase; /* 1 Instantiated, 2 Initialization Mode, 3 Step Mode, 4 Terminated (the adapter's PHASE_) */
    double time;
} HeldState;

typedef struct {
    fmi2Component inner; /* pythonfmu's */
    fmi2CallbackFunctions functions;
    char name[128];
    int state;
    double time;
    HeldState* held;
    size_t n_held, capacity;
} Shim;

static const char* state_name(int state)
{
    switch (state) {
    case StateInstantiated: return "Instantiated";
    case StateInitializationMode: return "Initialization Mode";
    case StateStepMode: return "Step Mode";
    case StateTerminated: return "Terminated";
    case StateError: return "Error";
    case StateFatal: return "Fatal";
    default: return "unknown";
    }
}

static int state_of_phase(int phase)
{
    switch (phase) {
    case 1: return StateInstantiated;
    case 2: return StateInitializationMode;
    case 3: return StateStepMode;
    default: return StateTerminated;
    }
}

static void shim_log(const fmi2CallbackFunctions* f, const char* name, const char* format, va_list args)
{
    char message[768];
    int n = snprintf(message, sizeof message, "%s: ", name ? name : "");
    if (n < 0 || (size_t)n >= sizeof message) n = 0;
    vsnprintf(message + n, sizeof message - (size_t)n, format, args);
    if (f && f->logger) f->logger(f->componentEnvironment, name ? name : "", 3, "logStatusError", "%s", message);
}

/* Log an error of the instance and move it to the Error state; returns fmi2Error. */
static fmi2Status shim_error(Shim* s, const char* format, ...)
    __attribute__((format(printf, 2, 3)));
static fmi2Status shim_error(Shim* s, const char* format, ...)
{
    va_list args;
    va_start(args, format);
    shim_log(&s->functions, s->name, format, args);
    va_end(args);
    if (s->state != StateFatal) s->state = StateError;
    return 3;
}

static void instantiate_error(const fmi2CallbackFunctions* f, const char* name, const char* format, ...)
    __attribute__((format(printf, 3, 4)));
static void instantiate_error(const fmi2CallbackFunctions* f, const char* name, const char* format, ...)
{
    va_list args;
    va_start(args, format);
    shim_log(f, name, format, args);
    va_end(args);
}

/* The state after pythonfmu's status: Error and Fatal are states of the instance too. */
static fmi2Status finish(Shim* s, fmi2Status status)
{
    if (status == 3 && s->state != StateFatal) s->state = StateError;
    if (status >= 4) s->state = StateFatal;
    return status;
}

/* After fmi2Fatal pythonfmu has released the instance's Python objects: nothing may be forwarded. */
#define BEGIN(function, mask)                                                                          \
    Shim* s = (Shim*)c;                                                                                \
    if (!s) return 3;                                                                                  \
    if (s->state == StateFatal) return 4;                                                              \
    if (!(s->state & (mask))) return shim_error(s, #function " may not be called in state %s", state_name(s->state))

#define INNER(type, name) FORWARD(type, name); if (!p) return finish(s, 4)

/* ---- value references ------------------------------------------------------------------------------ */

static const ShimVariable* variable_of(fmi2ValueReference vr)
{
    if (vr < SHIM_VARIABLE_COUNT && shim_variables[vr].vr == vr) return &shim_variables[vr];
    for (size_t i = 0; i < SHIM_VARIABLE_COUNT; i++)
        if (shim_variables[i].vr == vr) return &shim_variables[i];
    return NULL;
}

static const char* type_name(ShimType type)
{
    static const char* const names[] = {"Real", "Integer", "Boolean", "String"};
    return names[type];
}

/* 1 if every reference is a variable of `type` that may be read (get) or set (set) now; else logs, 0. */
static int references_ok(Shim* s, const char* function, const fmi2ValueReference vr[], size_t n, const void* values,
                         ShimType type, int set)
{
    if (n > 0 && (!vr || !values)) {
        shim_error(s, "%s: NULL value reference or value array", function);
        return 0;
    }
    for (size_t i = 0; i < n; i++) {
        const ShimVariable* v = variable_of(vr[i]);
        if (!v) {
            shim_error(s, "%s: unknown value reference %u", function, (unsigned)vr[i]);
            return 0;
        }
        if (v->type != type) {
            shim_error(s, "%s: variable %s (value reference %u) is of type %s", function, v->name, (unsigned)vr[i],
                       type_name(v->type));
            return 0;
        }
        if (!set) continue;
        if (v->causality == SHIM_OUTPUT || v->causality == SHIM_LOCAL || v->causality == SHIM_CALCULATED_PARAMETER
            || v->causality == SHIM_INDEPENDENT || v->variability == SHIM_CONSTANT) {
            shim_error(s, "%s: variable %s is %s and cannot be set", function, v->name,
                       v->causality == SHIM_OUTPUT ? "an output"
                       : v->variability == SHIM_CONSTANT ? "a constant" : "a local variable");
            return 0;
        }
        int allowed = StateInstantiated | StateInitializationMode;
        if (v->causality == SHIM_INPUT || v->variability == SHIM_TUNABLE) allowed |= StateStepMode;
        if (!(s->state & allowed)) {
            shim_error(s, "%s: %s %s cannot be set in state %s", function,
                       v->causality == SHIM_INPUT ? "input" : "fixed parameter", v->name, state_name(s->state));
            return 0;
        }
    }
    return 1;
}

/* ---- FMU states handed out ---------------------------------------------------------------------------- */

static HeldState* held_state(Shim* s, fmi2FMUstate state)
{
    for (size_t i = 0; state && i < s->n_held; i++)
        if (s->held[i].state == state) return &s->held[i];
    return NULL;
}

static int hold_state(Shim* s, fmi2FMUstate state, int phase, double time)
{
    if (s->n_held == s->capacity) {
        size_t capacity = s->capacity ? 2 * s->capacity : 8;
        HeldState* held = (HeldState*)realloc(s->held, capacity * sizeof *held);
        if (!held) return 0;
        s->held = held;
        s->capacity = capacity;
    }
    s->held[s->n_held++] = (HeldState){state, phase, time};
    return 1;
}

static void release_state(Shim* s, HeldState* h) { *h = s->held[--s->n_held]; }

static int phase_of_state(int state)
{
    switch (state) {
    case StateInstantiated: return 1;
    case StateInitializationMode: return 2;
    case StateStepMode: return 3;
    default: return 4;
    }
}

/* CRC-32 (IEEE 802.3, reflected, the one of zlib.crc32), bitwise: a state is a few kB. */
static uint32_t crc32_of(const unsigned char* data, size_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        crc ^= data[i];
        for (int k = 0; k < 8; k++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return crc ^ 0xFFFFFFFFu;
}

static uint32_t read_u32(const unsigned char* p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }

static uint64_t read_u64(const unsigned char* p) { return (uint64_t)read_u32(p) | (uint64_t)read_u32(p + 4) << 32; }

static double read_f64(const unsigned char* p)
{
    uint64_t bits = read_u64(p);
    double value;
    memcpy(&value, &bits, sizeof value);
    return value;
}

/* ---- instantiation ---------------------------------------------------------------------------------- */

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const void* callbacks, fmi2Boolean visible, fmi2Boolean logging)
{
    (void)logging; /* pythonfmu drops every message while logging is off; errors must reach the host */
    const fmi2CallbackFunctions* functions = (const fmi2CallbackFunctions*)callbacks;
    const char* instance = name ? name : "";
    if (!functions) return NULL; /* nobody to tell */
    if (type != 1) {
        instantiate_error(functions, instance, "fmi2Instantiate: %s is a co-simulation FMU only (fmuType %d refused)",
                          SHIM_MODEL_IDENTIFIER, (int)type);
        return NULL;
    }
    if (!guid || strcmp(guid, SHIM_GUID) != 0) {
        instantiate_error(functions, instance, "fmi2Instantiate: GUID %s is not this FMU's %s (a model description of "
                          "another build?)", guid ? guid : "(NULL)", SHIM_GUID);
        return NULL;
    }
    Shim* s = (Shim*)calloc(1, sizeof *s);
    if (!s) {
        instantiate_error(functions, instance, "fmi2Instantiate: out of memory");
        return NULL;
    }
    FORWARD(fmi2Component, fmi2Instantiate);
    if (!p) {
        free(s);
        instantiate_error(functions, instance, "fmi2Instantiate: pythonfmu's library %s_pythonfmu.so did not load",
                          SHIM_MODEL_IDENTIFIER);
        return NULL;
    }
    if (!host_python_checked) release_pythonfmu_state(); /* decides host_python before pythonfmu can start Python */
    s->inner = p(name, type, guid, resources, callbacks, visible, 1);
    release_pythonfmu_state();
    if (!s->inner) {
        free(s);
        return NULL; /* pythonfmu has logged why */
    }
    s->functions = *functions;
    snprintf(s->name, sizeof s->name, "%s", instance);
    s->state = StateInstantiated;
    return (fmi2Component)s;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Shim* s = (Shim*)c;
    if (!s) return;
    if (s->state != StateFatal) {
        FORWARD(fmi2Status, fmi2FreeFMUstate);
        for (size_t i = 0; p && i < s->n_held; i++) p(s->inner, &s->held[i].state); /* states the host forgot */
        void (*free_instance)(fmi2Component) = (void (*)(fmi2Component))symbol("fmi2FreeInstance");
        if (free_instance) free_instance(s->inner);
    } /* after fmi2Fatal pythonfmu's objects are gone already: leaking them is all that is safe */
    free(s->held);
    memset(s, 0, sizeof *s);
    free(s);
}

/* Logging stays on: the slave logs nothing but errors, and those are reported whatever the host asks. */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[])
{
    BEGIN(fmi2SetDebugLogging, ANY_INSTANCE);
    INNER(fmi2Status, fmi2SetDebugLogging);
    return finish(s, p(s->inner, 1, on ? n : 0, on ? cats : NULL));
}

/* ---- initialisation, termination, reset --------------------------------------------------------------- */

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real start, fmi2Boolean sd,
                                      fmi2Real stop)
{
    BEGIN(fmi2SetupExperiment, StateInstantiated);
    if (!isfinite(start) || (sd && !(stop >= start)))
        return shim_error(s, "fmi2SetupExperiment: start time %g s and stop time %g s are not a valid interval", start,
                          stop);
    INNER(fmi2Status, fmi2SetupExperiment);
    fmi2Status status = finish(s, checked(s->inner, p(s->inner, td, tol, start, sd, stop)));
    if (status <= 1) s->time = start;
    return status;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN(fmi2EnterInitializationMode, StateInstantiated);
    INNER(fmi2Status, fmi2EnterInitializationMode);
    fmi2Status status = finish(s, checked(s->inner, p(s->inner)));
    if (status <= 1) s->state = StateInitializationMode;
    return status;
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN(fmi2ExitInitializationMode, StateInitializationMode);
    INNER(fmi2Status, fmi2ExitInitializationMode);
    fmi2Status status = finish(s, checked(s->inner, p(s->inner)));
    if (status <= 1) s->state = StateStepMode;
    return status;
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN(fmi2Terminate, StateStepMode);
    INNER(fmi2Status, fmi2Terminate);
    fmi2Status status = finish(s, checked(s->inner, p(s->inner)));
    if (status <= 1) s->state = StateTerminated;
    return status;
}

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN(fmi2Reset, ANY_INSTANCE);
    INNER(fmi2Status, fmi2Reset);
    fmi2Status status = finish(s, checked(s->inner, p(s->inner)));
    if (status <= 1) { /* pythonfmu made a fresh slave: start values, Instantiated, time 0; held states stay */
        s->state = StateInstantiated;
        s->time = 0.0;
    }
    return status;
}

/* ---- variables -------------------------------------------------------------------------------------- */

/* Getters read the flag in Initialization Mode only: there an output is calculated from the parameters set,
 * and a parameter the component refuses is an error of that get. */
#define STRICT_GETTER(T, name, type)                                                                        \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, T value[])              \
    {                                                                                                      \
        BEGIN(name, MASK_GET);                                                                              \
        if (!references_ok(s, #name, vr, n, value, type, 0)) return 3;                                      \
        if (n == 0) return 0;                                                                               \
        INNER(fmi2Status, name);                                                                            \
        fmi2Status status = p(s->inner, vr, n, value);                                                      \
        return finish(s, s->state == StateInitializationMode ? checked(s->inner, status) : status);         \
    }
#define STRICT_SETTER(T, name, type)                                                                        \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, const T value[])        \
    {                                                                                                      \
        BEGIN(name, MASK_SET);                                                                              \
        if (!references_ok(s, #name, vr, n, value, type, 1)) return 3;                                      \
        if (n == 0) return 0;                                                                               \
        INNER(fmi2Status, name);                                                                            \
        return finish(s, p(s->inner, vr, n, value));                                                        \
    }

STRICT_GETTER(fmi2Real, fmi2GetReal, SHIM_REAL)
STRICT_GETTER(fmi2Integer, fmi2GetInteger, SHIM_INTEGER)
STRICT_GETTER(fmi2Boolean, fmi2GetBoolean, SHIM_BOOLEAN)
STRICT_GETTER(fmi2String, fmi2GetString, SHIM_STRING)
STRICT_SETTER(fmi2Real, fmi2SetReal, SHIM_REAL)
STRICT_SETTER(fmi2Integer, fmi2SetInteger, SHIM_INTEGER)
STRICT_SETTER(fmi2Boolean, fmi2SetBoolean, SHIM_BOOLEAN)
STRICT_SETTER(fmi2String, fmi2SetString, SHIM_STRING)

/* ---- FMU state -------------------------------------------------------------------------------------- */

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* state)
{
    BEGIN(fmi2GetFMUstate, MASK_GET_FMU_STATE);
    if (!state) return shim_error(s, "fmi2GetFMUstate: NULL state pointer");
    HeldState* old = held_state(s, *state);
    if (*state && !old) return shim_error(s, "fmi2GetFMUstate: *FMUstate is not NULL and not a state of this instance");
    if (!old && s->n_held >= MAX_HELD_STATES)
        return shim_error(s, "fmi2GetFMUstate: all %d FMU state copies are in use; free one first", MAX_HELD_STATES);
    INNER(fmi2Status, fmi2GetFMUstate);
    fmi2FMUstate fresh = NULL;
    fmi2Status status = finish(s, checked(s->inner, p(s->inner, &fresh)));
    if (status > 1) return status;
    if (old) { /* FMI: update the given state; pythonfmu makes a new one, so the old one goes */
        void* free_state = symbol("fmi2FreeFMUstate");
        if (free_state) ((fmi2Status (*)(fmi2Component, fmi2FMUstate*))free_state)(s->inner, &old->state);
        old->state = fresh;
        old->phase = phase_of_state(s->state);
        old->time = s->time;
    } else if (!hold_state(s, fresh, phase_of_state(s->state), s->time)) {
        return shim_error(s, "fmi2GetFMUstate: out of memory");
    }
    *state = fresh;
    return status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    BEGIN(fmi2SetFMUstate, ANY_INSTANCE);
    HeldState* h = held_state(s, state);
    if (!h) return shim_error(s, "fmi2SetFMUstate: not a state of this instance");
    INNER(fmi2Status, fmi2SetFMUstate);
    fmi2Status status = checked(s->inner, p(s->inner, state));
    if (status <= 1) {
        s->state = state_of_phase(h->phase);
        s->time = h->time;
    }
    return finish(s, status);
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* state)
{
    BEGIN(fmi2FreeFMUstate, ANY_INSTANCE);
    if (!state) return shim_error(s, "fmi2FreeFMUstate: NULL state pointer");
    if (!*state) return 0;
    HeldState* h = held_state(s, *state);
    if (!h) return shim_error(s, "fmi2FreeFMUstate: not a state of this instance");
    INNER(fmi2Status, fmi2FreeFMUstate);
    fmi2Status status = p(s->inner, state);
    release_state(s, h);
    *state = NULL;
    return finish(s, status);
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t* size)
{
    BEGIN(fmi2SerializedFMUstateSize, ANY_INSTANCE);
    if (!size || !held_state(s, state))
        return shim_error(s, "fmi2SerializedFMUstateSize: NULL size or not a state of this instance");
    INNER(fmi2Status, fmi2SerializedFMUstateSize);
    return finish(s, p(s->inner, state, size));
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    BEGIN(fmi2SerializeFMUstate, ANY_INSTANCE);
    if (!bytes || !held_state(s, state))
        return shim_error(s, "fmi2SerializeFMUstate: NULL bytes or not a state of this instance");
    fmi2Status (*state_size)(fmi2Component, fmi2FMUstate, size_t*) =
        (fmi2Status (*)(fmi2Component, fmi2FMUstate, size_t*))symbol("fmi2SerializedFMUstateSize");
    size_t needed = 0;
    if (!state_size || state_size(s->inner, state, &needed) > 1) return finish(s, 4);
    if (size < needed)
        return shim_error(s, "fmi2SerializeFMUstate: %lu bytes given, the state needs %lu", (unsigned long)size,
                          (unsigned long)needed);
    INNER(fmi2Status, fmi2SerializeFMUstate);
    return finish(s, p(s->inner, state, bytes, needed));
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate* state)
{
    BEGIN(fmi2DeSerializeFMUstate, ANY_INSTANCE);
    if (!state || (!bytes && size)) return shim_error(s, "fmi2DeSerializeFMUstate: NULL bytes or state pointer");
    const unsigned char* b = (const unsigned char*)bytes;
    if (size < STATE_HEADER_SIZE)
        return shim_error(s, "fmi2DeSerializeFMUstate: %lu bytes given, shorter than the %d-byte header of a state of "
                          "this FMU", (unsigned long)size, STATE_HEADER_SIZE);
    if (memcmp(b, "AUVPYST", 8) != 0 || read_u32(b + 12) != STATE_BYTE_ORDER)
        return shim_error(s, "fmi2DeSerializeFMUstate: not a serialised state of this FMU (bad magic or byte order)");
    if (read_u32(b + 8) != STATE_FORMAT_VERSION)
        return shim_error(s, "fmi2DeSerializeFMUstate: state format version %u, this FMU reads version %u",
                          (unsigned)read_u32(b + 8), STATE_FORMAT_VERSION);
    if (read_u64(b + 16) != (uint64_t)size)
        return shim_error(s, "fmi2DeSerializeFMUstate: %lu bytes given, the state's header says %llu",
                          (unsigned long)size, (unsigned long long)read_u64(b + 16));
    char guid[49];
    memcpy(guid, b + 24, 48);
    guid[48] = '\0';
    if (strcmp(guid, SHIM_GUID) != 0)
        return shim_error(s, "fmi2DeSerializeFMUstate: the state is of another FMU (GUID %.48s, this FMU's is %s)",
                          guid, SHIM_GUID);
    if (crc32_of(b + STATE_HEADER_SIZE, size - STATE_HEADER_SIZE) != read_u32(b + 72))
        return shim_error(s, "fmi2DeSerializeFMUstate: corrupt state (the payload fails its CRC-32 check)");
    int phase = (int)read_u32(b + 76);
    double time = read_f64(b + 80);
    if (phase < 1 || phase > 4 || !isfinite(time))
        return shim_error(s, "fmi2DeSerializeFMUstate: corrupt state (phase %d, time %g s)", phase, time);
    if (s->n_held >= MAX_HELD_STATES)
        return shim_error(s, "fmi2DeSerializeFMUstate: all %d FMU state copies are in use; free one first",
                          MAX_HELD_STATES);
    INNER(fmi2Status, fmi2DeSerializeFMUstate);
    fmi2FMUstate fresh = NULL;
    fmi2Status status = finish(s, p(s->inner, bytes, size, &fresh));
    if (status > 1) return status;
    /* The slave turns contents it cannot read into a state of no bytes (it has no logger then). */
    fmi2Status (*state_size)(fmi2Component, fmi2FMUstate, size_t*) =
        (fmi2Status (*)(fmi2Component, fmi2FMUstate, size_t*))symbol("fmi2SerializedFMUstateSize");
    size_t n = 0;
    if (!state_size || state_size(s->inner, fresh, &n) > 1 || n == 0) {
        fmi2Status (*free_state)(fmi2Component, fmi2FMUstate*) =
            (fmi2Status (*)(fmi2Component, fmi2FMUstate*))symbol("fmi2FreeFMUstate");
        if (free_state) free_state(s->inner, &fresh);
        return shim_error(s, "fmi2DeSerializeFMUstate: corrupt state (its contents are not a state of this FMU)");
    }
    if (!hold_state(s, fresh, phase, time)) return shim_error(s, "fmi2DeSerializeFMUstate: out of memory");
    *state = fresh;
    return status;
}

/* ---- stepping ------------------------------------------------------------------------------------------ */

/* The slave resets fmi_status on entering do_step and returns False (fmi2Discard) on every refusal, so an fmi2OK
 * step carries no error: the flag is read only after fmi2Discard (one Python call less per step). */
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior)
{
    BEGIN(fmi2DoStep, StateStepMode);
    if (!(isfinite(h) && h > 0.0))
        return shim_error(s, "fmi2DoStep: communication step %.17g s must be finite and > 0", h);
    /* The host must continue where the last step ended (FMI 2.0 section 4.2.2); the tolerance covers a host
     * that counts time as k h while the FMU adds the steps up. */
    double tolerance = 1e-9 * fmax(1.0, fabs(s->time));
    if (!isfinite(t) || fabs(t - s->time) > tolerance)
        return shim_error(s, "fmi2DoStep: communication point %.17g s is not the FMU's time %.17g s", t, s->time);
    if (!isfinite(t + h))
        return shim_error(s, "fmi2DoStep: communication step %.17g s from %.17g s ends past the largest finite time",
                          h, t);
    INNER(fmi2Status, fmi2DoStep);
    fmi2Status status = p(s->inner, t, h, no_set_prior);
    if (status == 2) status = checked(s->inner, status);
    if (status <= 1) s->time = t + h;
    return finish(s, status);
}

static fmi2Status unsupported(fmi2Component c, const char* function, const char* why)
{
    Shim* s = (Shim*)c;
    if (!s) return 3;
    if (s->state == StateFatal) return 4;
    return shim_error(s, "%s: %s", function, why);
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep", "no step is in progress (fmi2DoStep never returns fmi2Pending)");
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                               fmi2Real dz[])
{
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative", "not provided (providesDirectionalDerivative is false)");
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                              const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)n, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "not provided (canInterpolateInputs is false)");
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                               const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)n, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "not provided (maxOutputDerivativeOrder is 0)");
}

/* doStep never returns fmi2Pending: the asynchronous queries report the last successful time and that the
 * slave does not want to stop, nothing else. */
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status* v)
{
    (void)k, (void)v;
    BEGIN(fmi2GetStatus, MASK_STATUS);
    int was = s->state; /* a Discard, not an Error: the state stays */
    shim_error(s, "fmi2GetStatus: no asynchronous step to report on");
    s->state = was;
    return 2;
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* v)
{
    BEGIN(fmi2GetRealStatus, MASK_STATUS);
    if (k != 2 /* fmi2LastSuccessfulTime */ || !v) {
        int was = s->state;
        shim_error(s, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
        s->state = was;
        return 2;
    }
    *v = s->time;
    return 0;
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer* v)
{
    (void)k, (void)v;
    BEGIN(fmi2GetIntegerStatus, MASK_STATUS);
    int was = s->state;
    shim_error(s, "fmi2GetIntegerStatus: no Integer status is defined");
    s->state = was;
    return 2;
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v)
{
    BEGIN(fmi2GetBooleanStatus, MASK_STATUS);
    if (k != 3 /* fmi2Terminated */ || !v) {
        int was = s->state;
        shim_error(s, "fmi2GetBooleanStatus: only fmi2Terminated is available");
        s->state = was;
        return 2;
    }
    *v = 0;
    return 0;
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String* v)
{
    (void)k, (void)v;
    BEGIN(fmi2GetStringStatus, MASK_STATUS);
    int was = s->state;
    shim_error(s, "fmi2GetStringStatus: no String status is defined");
    s->state = was;
    return 2;
}
