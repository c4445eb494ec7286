/*
 * FMI 2.0 co-simulation status shim in front of a pythonfmu 0.7 library.
 *
 * Why: pythonfmu maps a Python exception to fmi2Fatal (and drops the
 * instance's Python objects) and a do_step returning False to fmi2Discard, so
 * a pythonfmu slave cannot report fmi2Error.  The slave instead never raises:
 * it logs the problem and sets its Integer variable of value reference 0
 * ("fmi_status") to 3.  This library exports the FMI 2.0 functions, forwards
 * each one to the pythonfmu library next to it (<this file's name without .so>
 * + "_pythonfmu.so") and, after a call that runs Python code and returned
 * fmi2OK or fmi2Discard, reads value reference 0: 3 turns the result into
 * fmi2Error (after fmi2DoStep only when it returned fmi2Discard; after the
 * setters not at all when compiled with -DSETTERS_NEVER_REFUSE).  pythonfmu also drops every log message while debug logging is
 * off, so the shim keeps it on (the slave logs errors only, which FMI wants
 * reported anyway).  Everything else passes through unchanged.
 *
 * Compiled with -DSTRICT_SHIM and the generated header of one FMU's variables (shim_variables.h, from
 * its model description: the GUID and, per value reference, name, type, causality and variability),
 * the shim is also the FMI 2.0 front of that FMU, as the project's native FMUs are
 * (fmus/common/native/fmi2Functions.c): it refuses with fmi2Error and a logged message, before any
 * Python runs, whatever the standard does not allow: a wrong GUID or Model Exchange at instantiation
 * (NULL), calls out of the state machine's order (doStep before initialisation or after terminate,
 * exitInitializationMode without enter), a doStep whose communication point is not the FMU's time or
 * whose step is not finite and > 0, unknown value references, the wrong type's getter or setter,
 * setting an output or local, a fixed parameter after initialisation, FMU states it did not hand out,
 * and serialised states whose header or CRC is wrong.  After fmi2Error the instance is in the Error
 * state (getters, FMU state, reset, free); after fmi2Fatal only fmi2FreeInstance is taken, and it does
 * not touch pythonfmu's already released objects.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;
typedef int fmi2Status; /* fmi2OK 0, fmi2Warning 1, fmi2Discard 2, fmi2Error 3, fmi2Fatal 4, fmi2Pending 5 */
typedef int fmi2Type;
typedef int fmi2StatusKind;

#define EXPORT __attribute__((visibility("default")))
#define STATUS_VR 0u
#define STATUS_ERROR 3

static void* library = NULL;
static pthread_once_t load_once = PTHREAD_ONCE_INIT;

static void load_library(void)
{
    Dl_info info;
    char path[4096];
    if (!dladdr((void*)&load_library, &info) || !info.dli_fname) return;
    size_t n = strlen(info.dli_fname);
    if (n < 3 || n + 16 >= sizeof path) return;
    memcpy(path, info.dli_fname, n - 3); /* strip ".so" */
    strcpy(path + n - 3, "_pythonfmu.so");
    library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!library) fprintf(stderr, "FMU status shim: cannot load %s: %s\n", path, dlerror());
}

static void* symbol(const char* name)
{
    pthread_once(&load_once, load_library);
    return library ? dlsym(library, name) : NULL;
}

#define FORWARD(type, name) static type (*p)() = NULL; if (!p) p = (type (*)())symbol(#name)

typedef fmi2Status (*get_integer_t)(fmi2Component, const fmi2ValueReference*, size_t, fmi2Integer*);

/* fmi2Error when the slave flagged one in value reference 0 after a call that returned OK or Discard. */
static fmi2Status checked(fmi2Component c, fmi2Status status)
{
    static get_integer_t get_integer = NULL;
    if (status != 0 && status != 2) return status;
    if (!get_integer) get_integer = (get_integer_t)symbol("fmi2GetInteger");
    fmi2ValueReference vr = STATUS_VR;
    fmi2Integer flag = 0;
    if (get_integer && get_integer(c, &vr, 1, &flag) == 0 && flag == STATUS_ERROR) return 3;
    return status;
}

EXPORT const char* fmi2GetTypesPlatform(void) { FORWARD(const char*, fmi2GetTypesPlatform); return p ? p() : "default"; }
EXPORT const char* fmi2GetVersion(void) { FORWARD(const char*, fmi2GetVersion); return p ? p() : "2.0"; }

/*
 * pythonfmu 0.7 keeps its interpreter state in a global std::shared_ptr that
 * fmi2Instantiate fills.  At process exit the C++ static destructor of that
 * global frees its control block first, then the library's fini function
 * finalizePythonInterpreter() resets the same (dangling) shared_ptr: an atomic
 * decrement at offset 8 of the freed 128-byte block (valgrind: "Invalid read of
 * size 4 ... in finalizePythonInterpreter ... 8 bytes inside a block of size 128
 * free'd").  In a free chunk that word is glibc's bk pointer unless the chunk sat
 * in the tcache, hence the occasional "corrupted double-linked list" abort.
 * When the host is a Python process (Py_IsInitialized() true before the first
 * instantiation) that state owns nothing (it neither initialised nor will
 * finalise Python), so the shim resets the global right after each
 * fmi2Instantiate; at exit both the destructor and the fini function then find
 * it empty.  In a host without Python the state owns the interpreter and is left alone.
 */
static int host_python_checked = 0, host_python = 0;

static void release_pythonfmu_state(void)
{
    if (!host_python_checked) {
        int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
        host_python = is_initialized && is_initialized();
        host_python_checked = 1;
    }
    if (!host_python) return;
    void (*finalize)(void) = (void (*)(void))symbol("finalizePythonInterpreter");
    if (finalize) finalize();
}

#ifndef STRICT_SHIM
EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const void* functions, fmi2Boolean visible, fmi2Boolean logging)
{
    FORWARD(fmi2Component, fmi2Instantiate);
    (void)logging; /* pythonfmu drops every message while logging is off; errors must reach the host */
    if (!p) return NULL;
    if (!host_python_checked) release_pythonfmu_state(); /* decides host_python before pythonfmu can start Python */
    fmi2Component c = p(name, type, guid, resources, functions, visible, 1);
    release_pythonfmu_state();
    return c;
}

EXPORT void fmi2FreeInstance(fmi2Component c) { FORWARD(void, fmi2FreeInstance); if (p) p(c); }

/* Logging stays on: the slave logs nothing but errors, and those are reported whatever the host asks. */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[])
{ FORWARD(fmi2Status, fmi2SetDebugLogging); return p ? p(c, 1, on ? n : 0, on ? cats : NULL) : 4; }

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real start,
                                      fmi2Boolean sd, fmi2Real stop)
{ FORWARD(fmi2Status, fmi2SetupExperiment); return p ? checked(c, p(c, td, tol, start, sd, stop)) : 4; }

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{ FORWARD(fmi2Status, fmi2EnterInitializationMode); return p ? checked(c, p(c)) : 4; }

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{ FORWARD(fmi2Status, fmi2ExitInitializationMode); return p ? checked(c, p(c)) : 4; }

EXPORT fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(fmi2Status, fmi2Terminate); return p ? checked(c, p(c)) : 4; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { FORWARD(fmi2Status, fmi2Reset); return p ? checked(c, p(c)) : 4; }

#define GETTER(T, name) \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, T value[]) \
    { FORWARD(fmi2Status, name); return p ? p(c, vr, n, value) : 4; }
/* SETTERS_NEVER_REFUSE (the component FMUs: values are checked at fmi2DoStep, never in a setter) skips reading
 * the flag after each set, one Python call less per fmi2SetReal. */
#ifdef SETTERS_NEVER_REFUSE
#define SETTER(T, name) \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, const T value[]) \
    { FORWARD(fmi2Status, name); return p ? p(c, vr, n, value) : 4; }
#else
#define SETTER(T, name) \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, const T value[]) \
    { FORWARD(fmi2Status, name); return p ? checked(c, p(c, vr, n, value)) : 4; }
#endif

GETTER(fmi2Real, fmi2GetReal)
GETTER(fmi2Integer, fmi2GetInteger)
GETTER(fmi2Boolean, fmi2GetBoolean)
GETTER(fmi2String, fmi2GetString)
SETTER(fmi2Real, fmi2SetReal)
SETTER(fmi2Integer, fmi2SetInteger)
SETTER(fmi2Boolean, fmi2SetBoolean)
SETTER(fmi2String, fmi2SetString)

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) { FORWARD(fmi2Status, fmi2GetFMUstate); return p ? p(c, s) : 4; }
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { FORWARD(fmi2Status, fmi2SetFMUstate); return p ? p(c, s) : 4; }
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) { FORWARD(fmi2Status, fmi2FreeFMUstate); return p ? p(c, s) : 4; }
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* n)
{ FORWARD(fmi2Status, fmi2SerializedFMUstateSize); return p ? p(c, s, n) : 4; }
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ FORWARD(fmi2Status, fmi2SerializeFMUstate); return p ? p(c, s, b, n) : 4; }
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s)
{ FORWARD(fmi2Status, fmi2DeSerializeFMUstate); return p ? p(c, b, n, s) : 4; }

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{ FORWARD(fmi2Status, fmi2GetDirectionalDerivative); return p ? p(c, u, nu, z, nz, dv, dz) : 4; }
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                              const fmi2Integer order[], const fmi2Real value[])
{ FORWARD(fmi2Status, fmi2SetRealInputDerivatives); return p ? p(c, vr, n, order, value) : 4; }
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                               const fmi2Integer order[], fmi2Real value[])
{ FORWARD(fmi2Status, fmi2GetRealOutputDerivatives); return p ? p(c, vr, n, order, value) : 4; }

/* The slaves reset fmi_status on entering do_step and return False (fmi2Discard) on every refusal, so an
 * fmi2OK step carries no error: the flag is read only after fmi2Discard (one Python call less per step). */
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior)
{
    FORWARD(fmi2Status, fmi2DoStep);
    if (!p) return 4;
    fmi2Status status = p(c, t, h, no_set_prior);
    return status == 2 ? checked(c, status) : status;
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(fmi2Status, fmi2CancelStep); return p ? p(c) : 4; }

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status* v)
{ FORWARD(fmi2Status, fmi2GetStatus); return p ? p(c, k, v) : 4; }
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* v)
{ FORWARD(fmi2Status, fmi2GetRealStatus); return p ? p(c, k, v) : 4; }
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer* v)
{ FORWARD(fmi2Status, fmi2GetIntegerStatus); return p ? p(c, k, v) : 4; }
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v)
{ FORWARD(fmi2Status, fmi2GetBooleanStatus); return p ? p(c, k, v) : 4; }
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String* v)
{ FORWARD(fmi2Status, fmi2GetStringStatus); return p ? p(c, k, v) : 4; }
#endif /* !STRICT_SHIM */

#ifdef STRICT_SHIM
#include "strict_shim.h"
#endif
