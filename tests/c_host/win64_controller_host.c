/* A Windows host for the native controller.fmu's win64 binary (tests/test_native_win64.py, run with wine
 * on Linux): LoadLibrary, output feedback, `steps` doSteps of h = 0.05 s with the inputs
 * y = exp(-0.05 k) cos(0.2 k), u = 2 + 0.01 sin(0.1 k), then one line "final <beta> <nu> <beta_unsaturated>".
 *
 * usage: win64_controller_host.exe <dll> <guid> <vr output_feedback> <vr altitude_deviation> <vr u>
 *                                  <vr beta> <vr nu> <vr beta_unsaturated> <steps>
 * Exit status: 0 success, 2 usage, 3 loading, 4 an FMI call failed.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <windows.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env, (void)category;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s %d] ", name, (int)status);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#define CHECK(call)                                                                                           \
    do {                                                                                                      \
        if ((call) > fmi2Warning) {                                                                           \
            fprintf(stderr, "%s failed\n", #call);                                                            \
            return 4;                                                                                         \
        }                                                                                                     \
    } while (0)

int main(int argc, char **argv)
{
    if (argc != 10) {
        fprintf(stderr, "usage: %s dll guid vr_output_feedback vr_y vr_u vr_beta vr_nu vr_beta_unsat steps\n",
                argv[0]);
        return 2;
    }
    HMODULE dll = LoadLibraryA(argv[1]);
    if (!dll) {
        fprintf(stderr, "cannot load %s (error %lu)\n", argv[1], (unsigned long)GetLastError());
        return 3;
    }
#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)(void (*)(void))GetProcAddress(dll, "fmi2" #name)
    LOAD(Instantiate); LOAD(SetupExperiment); LOAD(EnterInitializationMode); LOAD(ExitInitializationMode);
    LOAD(SetInteger); LOAD(SetReal); LOAD(GetReal); LOAD(DoStep); LOAD(Terminate); LOAD(FreeInstance);
    if (!Instantiate || !DoStep || !FreeInstance) {
        fprintf(stderr, "missing FMI functions\n");
        return 3;
    }
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("controller", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2False);
    if (!c) return 4;
    fmi2ValueReference vr_of = (fmi2ValueReference)atoi(argv[3]);
    fmi2ValueReference vr_in[2] = {(fmi2ValueReference)atoi(argv[4]), (fmi2ValueReference)atoi(argv[5])};
    fmi2ValueReference vr_out[3] = {(fmi2ValueReference)atoi(argv[6]), (fmi2ValueReference)atoi(argv[7]),
                                    (fmi2ValueReference)atoi(argv[8])};
    int steps = atoi(argv[9]);
    fmi2Integer one = 1;
    CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(EnterInitializationMode(c));
    CHECK(SetInteger(c, &vr_of, 1, &one));
    CHECK(ExitInitializationMode(c));
    double out[3] = {0.0, 0.0, 0.0};
    for (int k = 0; k < steps; k++) {
        double in[2] = {exp(-0.05 * k) * cos(0.2 * k), 2.0 + 0.01 * sin(0.1 * k)};
        CHECK(SetReal(c, vr_in, 2, in));
        CHECK(DoStep(c, k * 0.05, 0.05, fmi2True));
        CHECK(GetReal(c, vr_out, 3, out));
    }
    printf("final %.17g %.17g %.17g\n", out[0], out[1], out[2]);
    CHECK(Terminate(c));
    FreeInstance(c);
    FreeLibrary(dll);
    return 0;
}
