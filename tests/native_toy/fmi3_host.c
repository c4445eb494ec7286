/*
 * fmi3_host.c: a C host of the toy FMU's FMI 3.0 binary (no Python), for tests/test_native_fmi3_layer.py.
 *
 *   fmi3_host <toy.so> <instantiationToken> [cycles]
 *
 * It loads the binary with dlopen, runs `cycles` (default 100) load/instantiate/initialise/step/free/
 * unload cycles and a list of misuse
 * cases, and prints one line per case, "<case> <value>" (mostly an fmi3Status: 0 OK, 1 Warning,
 * 3 Error); the Python test holds the expected values.  The exit status is 0 when every case could be
 * run, 1 when the library or one of its functions could not be loaded, or a set-up call that must
 * succeed did not.  Log messages of the cases that expect them are counted, not shown, unless
 * FMI3_HOST_VERBOSE is set in the environment; the others go to stderr.
 */
#define _POSIX_C_SOURCE 200809L

#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

/* Value references of the toy (modelDescription3.xml). */
enum { VR_FMI_STATUS = 0, VR_TAU, VR_GAIN, VR_N, VR_LABEL, VR_U, VR_Y, VR_Y_GAIN, VR_TIME };

#define API(X)                             \
    X(fmi3GetVersion)                      \
    X(fmi3SetDebugLogging)                 \
    X(fmi3InstantiateModelExchange)        \
    X(fmi3InstantiateCoSimulation)         \
    X(fmi3InstantiateScheduledExecution)   \
    X(fmi3FreeInstance)                    \
    X(fmi3EnterInitializationMode)         \
    X(fmi3ExitInitializationMode)          \
    X(fmi3EnterEventMode)                  \
    X(fmi3Terminate)                       \
    X(fmi3Reset)                           \
    X(fmi3GetFloat32)                      \
    X(fmi3GetFloat64)                      \
    X(fmi3SetFloat64)                      \
    X(fmi3GetInt32)                        \
    X(fmi3SetInt32)                        \
    X(fmi3GetString)                       \
    X(fmi3SetString)                       \
    X(fmi3SetBoolean)                      \
    X(fmi3GetClock)                        \
    X(fmi3GetNumberOfVariableDependencies) \
    X(fmi3GetFMUState)                     \
    X(fmi3SetFMUState)                     \
    X(fmi3FreeFMUState)                    \
    X(fmi3SerializedFMUStateSize)          \
    X(fmi3SerializeFMUState)               \
    X(fmi3DeserializeFMUState)             \
    X(fmi3GetDirectionalDerivative)        \
    X(fmi3EnterConfigurationMode)          \
    X(fmi3GetContinuousStates)             \
    X(fmi3EnterStepMode)                   \
    X(fmi3DoStep)

typedef struct {
    void *library;
#define FIELD(name) name##TYPE *name;
    API(FIELD)
#undef FIELD
} Api;

static int verbose; /* FMI3_HOST_VERBOSE set: echo every message */

/* What the logger saw, per instance environment. */
typedef struct {
    int messages[5]; /* per fmi3Status */
    int quiet;       /* do not echo to stderr */
} LogCount;

static void log_message(fmi3InstanceEnvironment environment, fmi3Status status, fmi3String category,
                        fmi3String message)
{
    LogCount *count = environment;
    if (count && status >= fmi3OK && status <= fmi3Fatal) count->messages[status]++;
    if (!count || !count->quiet || verbose) fprintf(stderr, "[%d %s] %s\n", (int)status, category, message);
}

static int load(Api *api, const char *path)
{
    memset(api, 0, sizeof *api);
    api->library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!api->library) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        return 0;
    }
#define LOAD(name)                                                   \
    {                                                                \
        void *symbol = dlsym(api->library, #name);                   \
        if (!symbol) {                                               \
            fprintf(stderr, "dlsym %s: %s\n", #name, dlerror());     \
            return 0;                                                \
        }                                                            \
        memcpy(&api->name, &symbol, sizeof symbol);                  \
    }
    API(LOAD)
#undef LOAD
    return 1;
}

static void unload(Api *api)
{
    if (api->library) dlclose(api->library);
    api->library = NULL;
}

static const char *token;
static Api fmi;
static int failures; /* set-up calls that did not succeed */

static void report(const char *name, int value) { printf("%s %d\n", name, value); }

static void must(int ok, const char *what)
{
    if (!ok) {
        fprintf(stderr, "set-up failed: %s\n", what);
        failures++;
    }
}

static fmi3Instance instantiate_with(LogCount *count, fmi3Boolean logging_on)
{
    return fmi.fmi3InstantiateCoSimulation("toy", token, NULL, fmi3False, logging_on, fmi3False, fmi3False, NULL, 0,
                                           count, log_message, NULL);
}

static fmi3Status set_real(fmi3Instance s, fmi3ValueReference vr, double value)
{
    return fmi.fmi3SetFloat64(s, &vr, 1, &value, 1);
}

static double get_real(fmi3Instance s, fmi3ValueReference vr)
{
    double value = NAN;
    must(fmi.fmi3GetFloat64(s, &vr, 1, &value, 1) == fmi3OK, "fmi3GetFloat64");
    return value;
}

/* The local fmi_status: 0 after a call that succeeded, 3 after one that failed. */
static int get_status(fmi3Instance s)
{
    fmi3ValueReference vr = VR_FMI_STATUS;
    fmi3Int32 value = -1;
    must(fmi.fmi3GetInt32(s, &vr, 1, &value, 1) == fmi3OK, "fmi3GetInt32");
    return value;
}

static fmi3Status step(fmi3Instance s, double t, double h)
{
    fmi3Boolean event, terminate, early;
    double last;
    return fmi.fmi3DoStep(s, t, h, fmi3False, &event, &terminate, &early, &last);
}

/* Instantiated, tau = 0.5, u = 2, then (when `initialise`) Step Mode at t = 0. */
static fmi3Instance ready(LogCount *count, int initialise)
{
    fmi3Instance s = instantiate_with(count, fmi3False);
    must(s != NULL, "fmi3InstantiateCoSimulation");
    if (!s) return NULL;
    must(set_real(s, VR_TAU, 0.5) == fmi3OK, "set tau");
    must(set_real(s, VR_U, 2.0) == fmi3OK, "set u");
    if (initialise) {
        must(fmi.fmi3EnterInitializationMode(s, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3OK,
             "fmi3EnterInitializationMode");
        must(fmi.fmi3ExitInitializationMode(s) == fmi3OK, "fmi3ExitInitializationMode");
    }
    return s;
}

/* Cycles of dlopen, instantiate, initialise, 10 steps, terminate, free, dlclose: y must come out the
 * same every time. */
static void cycles(const char *path, int n)
{
    double first = NAN, last = NAN;
    int ok = 0;
    for (int k = 0; k < n; k++) {
        Api api;
        if (!load(&api, path)) {
            failures++;
            return;
        }
        Api saved = fmi;
        fmi = api;
        LogCount count = {{0}, 0};
        fmi3Instance s = ready(&count, 1);
        if (s) {
            int steps_ok = 1;
            for (int i = 0; i < 10; i++) steps_ok &= step(s, 0.1 * i, 0.1) == fmi3OK;
            double y = get_real(s, VR_Y);
            steps_ok &= fmi.fmi3Terminate(s) == fmi3OK;
            fmi.fmi3FreeInstance(s);
            if (k == 0) first = y;
            last = y;
            ok += steps_ok && y == first;
        }
        fmi = saved;
        unload(&api);
    }
    report("cycles_ok", ok);
    printf("cycles_y %.17g %.17g\n", first, last);
}

/* One misuse per instance: each case starts from a fresh one. */
static void misuse(void)
{
    LogCount count = {{0}, 1};
    fmi3Instance s;
    fmi3ValueReference vr;
    double value;

    s = ready(&count, 0);
    vr = 99, value = 1.0;
    report("unknown_vr", fmi.fmi3SetFloat64(s, &vr, 1, &value, 1));
    report("unknown_vr_then_enter_init", fmi.fmi3EnterInitializationMode(s, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 0);
    {
        fmi3Int32 i = 3;
        vr = VR_TAU;
        report("wrong_type_setter", fmi.fmi3SetInt32(s, &vr, 1, &i, 1));
    }
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 0);
    report("set_output", set_real(s, VR_Y, 1.0));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 0);
    report("set_time", set_real(s, VR_TIME, 1.0));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 1);
    report("set_input_in_step_mode", set_real(s, VR_U, 1.0));
    report("set_tunable_in_step_mode", set_real(s, VR_GAIN, 2.0));
    report("set_fixed_in_step_mode", set_real(s, VR_TAU, 1.0));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 1);
    {
        fmi3ValueReference vrs[2] = {VR_U, VR_Y};
        double values[2] = {1.0, 2.0};
        report("nvalues_mismatch", fmi.fmi3SetFloat64(s, vrs, 2, values, 1));
    }
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 0);
    report("dostep_before_init", step(s, 0.0, 0.1));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 1);
    must(step(s, 0.0, 0.1) == fmi3OK, "step");
    must(fmi.fmi3Terminate(s) == fmi3OK, "fmi3Terminate");
    report("get_after_terminate", isfinite(get_real(s, VR_Y)) ? fmi3OK : fmi3Error);
    report("dostep_after_terminate", step(s, 0.1, 0.1));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 1);
    must(step(s, 0.0, 0.1) == fmi3OK, "step");
    report("time_jump", step(s, 0.6, 0.1));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 1);
    report("set_nan_input", set_real(s, VR_U, NAN));
    report("dostep_nan_input", step(s, 0.0, 0.1));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 1);
    report("nan_step", step(s, 0.0, NAN));
    fmi.fmi3FreeInstance(s);
    s = ready(&count, 1);
    report("zero_step", step(s, 0.0, 0.0));
    fmi.fmi3FreeInstance(s);
    s = ready(&count, 1);
    report("negative_step", step(s, 0.0, -0.1));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 1);
    {
        fmi3Boolean event;
        double last;
        report("dostep_null_pointer", fmi.fmi3DoStep(s, 0.0, 0.1, fmi3False, &event, NULL, &event, &last));
    }
    fmi.fmi3FreeInstance(s);

    /* stopTime: a step past it is an error, one up to it is not */
    s = ready(&count, 0);
    must(fmi.fmi3EnterInitializationMode(s, fmi3False, 0.0, 0.0, fmi3True, 0.25) == fmi3OK, "enter init");
    must(fmi.fmi3ExitInitializationMode(s) == fmi3OK, "exit init");
    report("step_to_stop_time", step(s, 0.0, 0.25));
    report("step_past_stop_time", step(s, 0.25, 0.1));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 0);
    report("start_time_nan", fmi.fmi3EnterInitializationMode(s, fmi3False, 0.0, NAN, fmi3False, 0.0));
    fmi.fmi3FreeInstance(s);

    /* tau <= 0: the model refuses it in fmi3ExitInitializationMode */
    s = ready(&count, 0);
    must(set_real(s, VR_TAU, -1.0) == fmi3OK, "set tau");
    must(fmi.fmi3EnterInitializationMode(s, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3OK, "enter init");
    report("tau_negative_exit_init", fmi.fmi3ExitInitializationMode(s));
    fmi.fmi3FreeInstance(s);

    /* the types and functions this FMU does not have */
    s = ready(&count, 1);
    {
        fmi3Float32 f = 0.0f;
        fmi3Clock clock = fmi3False;
        fmi3Boolean b = fmi3True;
        vr = 0;
        report("get_float32_empty", fmi.fmi3GetFloat32(s, NULL, 0, NULL, 0));
        report("get_clock_empty", fmi.fmi3GetClock(s, NULL, 0, NULL));
        report("get_float32", fmi.fmi3GetFloat32(s, &vr, 1, &f, 1));
        fmi.fmi3FreeInstance(s);
        s = ready(&count, 1);
        report("set_boolean", fmi.fmi3SetBoolean(s, &vr, 1, &b, 1));
        fmi.fmi3FreeInstance(s);
        s = ready(&count, 1);
        report("get_clock", fmi.fmi3GetClock(s, &vr, 1, &clock));
    }
    fmi.fmi3FreeInstance(s);
    s = ready(&count, 1);
    report("enter_event_mode", fmi.fmi3EnterEventMode(s));
    fmi.fmi3FreeInstance(s);
    s = ready(&count, 1);
    report("enter_step_mode", fmi.fmi3EnterStepMode(s));
    fmi.fmi3FreeInstance(s);
    s = ready(&count, 0);
    report("enter_configuration_mode", fmi.fmi3EnterConfigurationMode(s));
    fmi.fmi3FreeInstance(s);
    s = ready(&count, 1);
    {
        double x;
        report("get_continuous_states", fmi.fmi3GetContinuousStates(s, &x, 1));
    }
    fmi.fmi3FreeInstance(s);
    s = ready(&count, 1);
    {
        size_t n;
        report("number_of_dependencies", fmi.fmi3GetNumberOfVariableDependencies(s, VR_Y, &n));
    }
    fmi.fmi3FreeInstance(s);

    /* a NULL instance: Error, no crash, nothing logged (there is nothing to log with) */
    {
        double x;
        fmi3FMUState state = NULL;
        report("null_instance_dostep", step(NULL, 0.0, 0.1));
        report("null_instance_get", fmi.fmi3GetFloat64(NULL, &vr, 1, &x, 1));
        report("null_instance_get_state", fmi.fmi3GetFMUState(NULL, &state));
        report("null_instance_directional", fmi.fmi3GetDirectionalDerivative(NULL, NULL, 0, NULL, 0, NULL, 0, NULL, 0));
        fmi.fmi3FreeInstance(NULL);
    }

    /* no logMessage callback: refusals still work */
    s = fmi.fmi3InstantiateCoSimulation("quiet", token, NULL, fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0, NULL,
                                        NULL, NULL);
    report("no_logger_instance", s != NULL);
    vr = 99, value = 0.0;
    report("no_logger_unknown_vr", s ? (int)fmi.fmi3SetFloat64(s, &vr, 1, &value, 1) : -1);
    fmi.fmi3FreeInstance(s);
    s = fmi.fmi3InstantiateCoSimulation("quiet", "{wrong}", NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0,
                                        NULL, NULL, NULL);
    report("no_logger_wrong_token", s != NULL);
}

/* Instantiation refusals: NULL and a message each. */
static void instantiation(void)
{
    LogCount count = {{0}, 1};
    fmi3Instance s;
    s = fmi.fmi3InstantiateCoSimulation("toy", "{00000000-0000-0000-0000-000000000000}", NULL, fmi3False, fmi3False,
                                        fmi3False, fmi3False, NULL, 0, &count, log_message, NULL);
    report("wrong_token_instance", s != NULL);
    s = fmi.fmi3InstantiateCoSimulation("toy", NULL, NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, &count,
                                        log_message, NULL);
    report("null_token_instance", s != NULL);
    s = fmi.fmi3InstantiateCoSimulation("", token, NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, &count,
                                        log_message, NULL);
    report("empty_name_instance", s != NULL);
    s = fmi.fmi3InstantiateCoSimulation("toy", token, NULL, fmi3False, fmi3False, fmi3True, fmi3False, NULL, 0, &count,
                                        log_message, NULL);
    report("event_mode_used_instance", s != NULL);
    {
        fmi3ValueReference vr = VR_Y;
        s = fmi.fmi3InstantiateCoSimulation("toy", token, NULL, fmi3False, fmi3False, fmi3False, fmi3False, &vr, 1,
                                            &count, log_message, NULL);
        report("intermediate_variables_instance", s != NULL);
    }
    s = fmi.fmi3InstantiateModelExchange("toy", token, NULL, fmi3False, fmi3False, &count, log_message);
    report("model_exchange_instance", s != NULL);
    s = fmi.fmi3InstantiateScheduledExecution("toy", token, NULL, fmi3False, fmi3False, &count, log_message, NULL, NULL,
                                              NULL);
    report("scheduled_execution_instance", s != NULL);
    report("instantiation_errors_logged", count.messages[fmi3Error]);
}

/* The Error state: getters and fmi3SetFMUState work, the rest is refused; fmi3Reset starts over. */
static void error_state(void)
{
    LogCount count = {{0}, 1};
    fmi3Instance s = ready(&count, 1);
    fmi3FMUState state = NULL;
    must(step(s, 0.0, 0.1) == fmi3OK, "step");
    must(fmi.fmi3GetFMUState(s, &state) == fmi3OK, "fmi3GetFMUState");
    double y_saved = get_real(s, VR_Y);
    report("error_entered", step(s, 5.0, 0.1)); /* a time jump */
    report("error_status_variable", get_status(s));
    {
        fmi3ValueReference vr = VR_Y;
        double y;
        report("error_get", fmi.fmi3GetFloat64(s, &vr, 1, &y, 1));
    }
    report("error_set", set_real(s, VR_U, 1.0));
    report("error_dostep", step(s, 0.1, 0.1));
    report("error_terminate", fmi.fmi3Terminate(s));
    {
        fmi3FMUState other = NULL;
        report("error_get_state", fmi.fmi3GetFMUState(s, &other));
    }
    {
        size_t size = 0;
        report("error_serialized_size", fmi.fmi3SerializedFMUStateSize(s, state, &size));
    }
    report("error_debug_logging", fmi.fmi3SetDebugLogging(s, fmi3False, 0, NULL));
    report("error_set_state", fmi.fmi3SetFMUState(s, state));
    report("error_restored_y_equal", get_real(s, VR_Y) == y_saved);
    report("error_restored_dostep", step(s, 0.1, 0.1));
    report("restored_status_variable", get_status(s));
    must(fmi.fmi3FreeFMUState(s, &state) == fmi3OK && state == NULL, "fmi3FreeFMUState");
    report("error_again", step(s, 7.0, 0.1));
    report("error_reset", fmi.fmi3Reset(s));
    report("reset_y_start", get_real(s, VR_Y) == 0.0);
    {
        fmi3ValueReference vr = VR_TAU;
        double tau = NAN;
        must(fmi.fmi3GetFloat64(s, &vr, 1, &tau, 1) == fmi3OK, "get tau");
        report("reset_tau_start", tau == 1.0);
    }
    report("reset_enter_init", fmi.fmi3EnterInitializationMode(s, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    report("reset_exit_init", fmi.fmi3ExitInitializationMode(s));
    report("reset_dostep", step(s, 0.0, 0.1));
    report("errors_logged", count.messages[fmi3Error]);
    fmi.fmi3FreeInstance(s);
}

/* Getters in Instantiated give the start values; Int32 and String accessors. */
static void accessors(void)
{
    LogCount count = {{0}, 1};
    fmi3Instance s = instantiate_with(&count, fmi3False);
    must(s != NULL, "instantiate");
    fmi3ValueReference vr = VR_TAU;
    double tau = NAN;
    report("instantiated_get", fmi.fmi3GetFloat64(s, &vr, 1, &tau, 1));
    report("instantiated_tau_start", tau == 1.0);
    {
        fmi3ValueReference vrs[2] = {VR_N, VR_FMI_STATUS};
        fmi3Int32 set = 4, got[2] = {-1, -1};
        report("set_int32", fmi.fmi3SetInt32(s, vrs, 1, &set, 1));
        report("get_int32", fmi.fmi3GetInt32(s, vrs, 2, got, 2));
        report("int32_values", got[0] == 4 && got[1] == 0);
    }
    {
        fmi3ValueReference v = VR_LABEL;
        fmi3String set = "filter", got = NULL;
        report("set_string", fmi.fmi3SetString(s, &v, 1, &set, 1));
        report("get_string", fmi.fmi3GetString(s, &v, 1, &got, 1));
        report("string_value", got && strcmp(got, "filter") == 0);
    }
    must(fmi.fmi3EnterInitializationMode(s, fmi3False, 0.0, 1.5, fmi3False, 0.0) == fmi3OK, "enter init");
    must(set_real(s, VR_GAIN, 2.0) == fmi3OK, "set gain");
    report("init_time", get_real(s, VR_TIME) == 1.5);
    must(fmi.fmi3ExitInitializationMode(s) == fmi3OK, "exit init");
    must(set_real(s, VR_U, 1.0) == fmi3OK, "set u");
    {
        fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
        double last = NAN;
        report("dostep_flags", fmi.fmi3DoStep(s, 1.5, 0.25, fmi3True, &event, &terminate, &early, &last));
        report("dostep_flags_false", !event && !terminate && !early);
        report("dostep_last_time", last == 1.75);
    }
    /* y = 1 - exp(-0.25), tau = 1 */
    report("step_y_exact", fabs(get_real(s, VR_Y) - (1.0 - exp(-0.25))) <= 1e-15);
    report("step_y_gain", get_real(s, VR_Y_GAIN) == 2.0 * get_real(s, VR_Y));
    report("step_time", get_real(s, VR_TIME) == 1.75);
    {
        fmi3ValueReference v = VR_LABEL;
        fmi3String set = "late";
        report("set_fixed_string_in_step_mode", fmi.fmi3SetString(s, &v, 1, &set, 1));
    }
    fmi.fmi3FreeInstance(s);
}

/* Debug logging: logEvents messages only while logging is on; n = 2 gives one message per two steps. */
static void logging(void)
{
    LogCount count = {{0}, 1};
    fmi3Instance s = instantiate_with(&count, fmi3False);
    fmi3ValueReference vr = VR_N;
    fmi3Int32 n = 2;
    must(s && fmi.fmi3SetInt32(s, &vr, 1, &n, 1) == fmi3OK, "set n");
    must(set_real(s, VR_TAU, 0.5) == fmi3OK, "set tau");
    must(fmi.fmi3EnterInitializationMode(s, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3OK, "enter init");
    must(fmi.fmi3ExitInitializationMode(s) == fmi3OK, "exit init");
    for (int i = 0; i < 4; i++) must(step(s, 0.1 * i, 0.1) == fmi3OK, "step");
    report("logging_off_messages", count.messages[fmi3OK]);
    const fmi3String events[1] = {"logEvents"};
    report("debug_logging_on", fmi.fmi3SetDebugLogging(s, fmi3True, 1, events));
    for (int i = 4; i < 8; i++) must(step(s, 0.1 * i, 0.1) == fmi3OK, "step");
    report("logging_on_messages", count.messages[fmi3OK]);
    const fmi3String unknown[1] = {"logNoSuchThing"};
    report("debug_logging_unknown_category", fmi.fmi3SetDebugLogging(s, fmi3True, 1, unknown));
    report("debug_logging_null_categories", fmi.fmi3SetDebugLogging(s, fmi3True, 2, NULL));
    fmi.fmi3FreeInstance(s);
}

/* FMU states: a serialised round trip restores the output exactly; the pool has MAX_SAVED_STATES = 8. */
static void fmu_states(void)
{
    LogCount count = {{0}, 1};
    fmi3Instance s = ready(&count, 1);
    for (int i = 0; i < 3; i++) must(step(s, 0.1 * i, 0.1) == fmi3OK, "step");
    fmi3FMUState state = NULL;
    must(fmi.fmi3GetFMUState(s, &state) == fmi3OK, "fmi3GetFMUState");
    double y_saved = get_real(s, VR_Y);
    size_t size = 0;
    report("serialized_size", fmi.fmi3SerializedFMUStateSize(s, state, &size));
    unsigned char *bytes = malloc(size + 16);
    must(bytes != NULL, "malloc");
    report("serialize", fmi.fmi3SerializeFMUState(s, state, bytes, size));
    must(fmi.fmi3FreeFMUState(s, &state) == fmi3OK, "fmi3FreeFMUState");
    /* go on; remember where the continuation goes */
    must(set_real(s, VR_U, -1.0) == fmi3OK, "set u");
    for (int i = 3; i < 6; i++) must(step(s, 0.1 * i, 0.1) == fmi3OK, "step");
    double y_later = get_real(s, VR_Y);
    fmi3FMUState restored = NULL;
    report("deserialize", fmi.fmi3DeserializeFMUState(s, bytes, size, &restored));
    report("set_deserialized", fmi.fmi3SetFMUState(s, restored));
    report("roundtrip_y_exact", get_real(s, VR_Y) == y_saved);
    must(set_real(s, VR_U, -1.0) == fmi3OK, "set u");
    for (int i = 3; i < 6; i++) must(step(s, 0.1 * i, 0.1) == fmi3OK, "step");
    report("roundtrip_continuation_exact", get_real(s, VR_Y) == y_later);
    must(fmi.fmi3FreeFMUState(s, &restored) == fmi3OK, "free");
    report("free_null_state", fmi.fmi3FreeFMUState(s, &restored)); /* *FMUState == NULL: nothing to do */
    fmi.fmi3FreeInstance(s);

    /* serialised bytes restore into another instance */
    s = ready(&count, 1);
    restored = NULL;
    report("deserialize_other_instance", fmi.fmi3DeserializeFMUState(s, bytes, size, &restored));
    report("set_other_instance", fmi.fmi3SetFMUState(s, restored));
    report("other_instance_y_exact", get_real(s, VR_Y) == y_saved);
    fmi.fmi3FreeInstance(s);

    /* a state handle of another instance */
    {
        fmi3Instance a = ready(&count, 1), b = ready(&count, 1);
        fmi3FMUState of_a = NULL;
        must(fmi.fmi3GetFMUState(a, &of_a) == fmi3OK, "get state");
        report("foreign_state", fmi.fmi3SetFMUState(b, of_a));
        fmi.fmi3FreeInstance(a);
        fmi.fmi3FreeInstance(b);
    }

    s = ready(&count, 1);
    restored = NULL;
    report("deserialize_wrong_size", fmi.fmi3DeserializeFMUState(s, bytes, size - 1, &restored));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 1);
    unsigned int seed = 12345u;
    for (size_t i = 0; i < size; i++) {
        seed = seed * 1103515245u + 12345u;
        bytes[i] = (unsigned char)(seed >> 16);
    }
    restored = NULL;
    report("deserialize_garbage", fmi.fmi3DeserializeFMUState(s, bytes, size, &restored));
    fmi.fmi3FreeInstance(s);

    s = ready(&count, 1);
    report("deserialize_null", fmi.fmi3DeserializeFMUState(s, NULL, size, &restored));
    fmi.fmi3FreeInstance(s);

    /* a wrong buffer size for serialisation */
    s = ready(&count, 1);
    state = NULL;
    must(fmi.fmi3GetFMUState(s, &state) == fmi3OK, "get state");
    report("serialize_wrong_size", fmi.fmi3SerializeFMUState(s, state, bytes, size + 16));
    fmi.fmi3FreeInstance(s);

    /* more states than the pool holds */
    s = ready(&count, 1);
    fmi3FMUState states[9] = {NULL};
    int got = 0;
    for (int i = 0; i < 8; i++) got += fmi.fmi3GetFMUState(s, &states[i]) == fmi3OK;
    report("states_got", got);
    report("state_9", fmi.fmi3GetFMUState(s, &states[8]));
    fmi.fmi3FreeInstance(s);

    /* freeing makes room; a handle reused overwrites its copy */
    s = ready(&count, 1);
    for (int i = 0; i < 8; i++) states[i] = NULL;
    for (int i = 0; i < 8; i++) must(fmi.fmi3GetFMUState(s, &states[i]) == fmi3OK, "get state");
    must(fmi.fmi3FreeFMUState(s, &states[3]) == fmi3OK, "free state");
    report("state_after_free", fmi.fmi3GetFMUState(s, &states[3]));
    report("state_overwrite", fmi.fmi3GetFMUState(s, &states[0]));
    fmi.fmi3FreeInstance(s);
    free(bytes);
}

/* Two instances in one process do not share anything. */
static void two_instances(void)
{
    LogCount count = {{0}, 1};
    fmi3Instance a = ready(&count, 1), b = ready(&count, 1);
    must(set_real(b, VR_U, -4.0) == fmi3OK, "set u");
    must(step(a, 0.0, 0.5) == fmi3OK && step(b, 0.0, 0.5) == fmi3OK, "step");
    report("two_instances_independent", get_real(a, VR_Y) == -0.5 * get_real(b, VR_Y));
    fmi.fmi3FreeInstance(a);
    fmi.fmi3FreeInstance(b);
}

int main(int argc, char **argv)
{
    if (argc != 3 && argc != 4) {
        fprintf(stderr, "usage: %s <toy.so> <instantiationToken> [cycles]\n", argv[0]);
        return 2;
    }
    token = argv[2];
    verbose = getenv("FMI3_HOST_VERBOSE") != NULL;
    cycles(argv[1], argc == 4 ? atoi(argv[3]) : 100);
    if (!load(&fmi, argv[1])) return 1;
    printf("version %s\n", fmi.fmi3GetVersion());
    misuse();
    instantiation();
    error_state();
    accessors();
    logging();
    fmu_states();
    two_instances();
    unload(&fmi);
    return failures ? 1 : 0;
}
