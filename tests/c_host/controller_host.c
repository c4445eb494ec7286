/* A minimal non-Python FMI 2.0 co-simulation host for controller.fmu (tests/test_c_host.py).
 *
 * usage: controller_host <unzipped fmu dir> <model identifier> <guid> <steps> <exit mode>
 *                        <vr output_feedback> <vr altitude_deviation> <vr u> <vr beta> <vr nu>
 * exit mode: "return"  free the instance, dlclose the library and return from main (the library's
 *                      destructor then finalises the embedded interpreter);
 *            "_exit"   free the instance and _exit(0) without unloading anything.
 * Prints one line per step: "<k> <beta> <nu>" with 17 significant digits.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    fprintf(stderr, "[%s %d %s] %s\n", name, (int)status, category ? category : "", message);
}

#define LOAD(handle, type, name)                                                  \
    type *name = (type *)dlsym(handle, #name);                                    \
    if (!name) {                                                                  \
        fprintf(stderr, "missing symbol %s\n", #name);                          \
        return 3;                                                                 \
    }

#define CHECK(call)                                                               \
    do {                                                                          \
        fmi2Status s_ = (call);                                                   \
        if (s_ != fmi2OK) {                                                       \
            fprintf(stderr, "%s failed with status %d\n", #call, (int)s_);       \
            return 4;                                                             \
        }                                                                         \
    } while (0)

int main(int argc, char **argv) {
    if (argc != 11) {
        fprintf(stderr, "usage: %s dir model guid steps exitmode vr_of vr_y vr_u vr_beta vr_nu\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3], *exit_mode = argv[5];
    int steps = atoi(argv[4]);
    fmi2ValueReference vr_output_feedback = (fmi2ValueReference)atoi(argv[6]);
    fmi2ValueReference vr_in[2] = {(fmi2ValueReference)atoi(argv[7]), (fmi2ValueReference)atoi(argv[8])};
    fmi2ValueReference vr_out[2] = {(fmi2ValueReference)atoi(argv[9]), (fmi2ValueReference)atoi(argv[10])};

    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 3;
    }
    LOAD(lib, fmi2InstantiateTYPE, fmi2Instantiate)
    LOAD(lib, fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(lib, fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(lib, fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(lib, fmi2SetIntegerTYPE, fmi2SetInteger)
    LOAD(lib, fmi2SetRealTYPE, fmi2SetReal)
    LOAD(lib, fmi2GetRealTYPE, fmi2GetReal)
    LOAD(lib, fmi2DoStepTYPE, fmi2DoStep)
    LOAD(lib, fmi2TerminateTYPE, fmi2Terminate)
    LOAD(lib, fmi2FreeInstanceTYPE, fmi2FreeInstance)

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("controller", fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 4;
    }
    const double h = 0.05;
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(fmi2EnterInitializationMode(c));
    fmi2Integer one = 1;
    CHECK(fmi2SetInteger(c, &vr_output_feedback, 1, &one));
    CHECK(fmi2ExitInitializationMode(c));
    for (int k = 0; k < steps; ++k) {
        /* The same input sequence as the Python side of the test. */
        fmi2Real in[2] = {1.0 * exp(-0.05 * k) * cos(0.2 * k), 2.0 + 0.01 * sin(0.1 * k)};
        CHECK(fmi2SetReal(c, vr_in, 2, in));
        CHECK(fmi2DoStep(c, k * h, h, fmi2True));
        fmi2Real out[2];
        CHECK(fmi2GetReal(c, vr_out, 2, out));
        printf("%d %.17g %.17g\n", k + 1, out[0], out[1]);
    }
    CHECK(fmi2Terminate(c));
    fmi2FreeInstance(c);
    fflush(stdout);
    fflush(stderr);
    if (strcmp(exit_mode, "_exit") == 0) {
        /* Skip the library destructor that would run Py_Finalize with numpy and scipy loaded. */
        _exit(0);
    }
    dlclose(lib);
    fprintf(stderr, "returning from main\n");
    return 0;
}
