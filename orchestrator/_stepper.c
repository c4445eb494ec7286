/*
 * orchestrator._stepper: one Gauss-Seidel macro step of the master in C.
 *
 * FmuSystem.step in Python costs about 33 us per macro step around the nine
 * FMI calls of the three FMUs (ctypes argument conversion, the Python loop,
 * copying values between ctypes arrays and lists); the calls themselves,
 * pythonfmu's wrapper and the slaves' Python get/set included, take about
 * 13 us (benchmarks/run_benchmarks.py, part "floor").  This does the same
 * loop in C over a plan the master prepares once (orchestrator/master.py,
 * _StepperSlave), with the same order and the same checks:
 *
 *   for each slave, in the SSD's order:
 *     inputs <- buffer[in_src]; fmi2SetReal (if any inputs)
 *     fmi2DoStep(t, h, noSetFMUStatePriorToCurrentPoint = fmi2True)
 *     fmi2GetReal straight into buffer[out_lo : out_lo + n_out]
 *   a status above fmi2Warning stops the step there.
 *
 * The GIL stays held: pythonfmu's calls take it anyway (PyGILState_Ensure on
 * a thread that holds it only counts), and a native FMU's doStep then holds
 * it too, which the master, single-threaded, does not mind.
 *
 * step(plan, n_slaves, buffer, n_buffer, t, h, seconds) -> code
 *   plan, buffer, seconds: addresses (ints) of the _StepperSlave array, the
 *   double buffer and 3 doubles accumulating the wall time (s) spent in
 *   fmi2SetReal, fmi2DoStep and fmi2GetReal.
 *   code 0: done, every buffer value finite; 1: done, a NaN or Inf in the
 *   buffer; >= 16: slave k refused call c (0 set, 1 doStep, 2 get) with FMI
 *   status s: code = 16 + 8 * (3 k + c) + s.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stddef.h>
#include <time.h>

typedef int (*set_real_t)(void*, const unsigned int*, size_t, const double*);
typedef int (*do_step_t)(void*, double, double, int);
typedef int (*get_real_t)(void*, const unsigned int*, size_t, double*);

/* Layout mirrored by orchestrator.master._StepperSlave (ctypes.Structure). */
typedef struct {
    void* component;
    set_real_t set_real;
    do_step_t do_step;
    get_real_t get_real;
    const unsigned int* in_vrs;
    size_t n_in;
    double* in_values;
    const long* in_src;
    const unsigned int* out_vrs;
    size_t n_out;
    long out_lo;
} slave_t;

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static PyObject* step(PyObject* self, PyObject* const* args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "step(plan, n_slaves, buffer, n_buffer, t, h, seconds) takes 7 arguments");
        return NULL;
    }
    slave_t* plan = (slave_t*)PyLong_AsVoidPtr(args[0]);
    long n_slaves = PyLong_AsLong(args[1]);
    double* buffer = (double*)PyLong_AsVoidPtr(args[2]);
    long n_buffer = PyLong_AsLong(args[3]);
    double t = PyFloat_AsDouble(args[4]);
    double h = PyFloat_AsDouble(args[5]);
    double* seconds = (double*)PyLong_AsVoidPtr(args[6]);
    if (PyErr_Occurred()) return NULL;
    if (!plan || !buffer || !seconds) {
        PyErr_SetString(PyExc_ValueError, "step: null plan, buffer or seconds address");
        return NULL;
    }
    for (long k = 0; k < n_slaves; k++) {
        slave_t* s = &plan[k];
        double started;
        int status;
        if (s->n_in) {
            for (size_t i = 0; i < s->n_in; i++) s->in_values[i] = buffer[s->in_src[i]];
            started = now();
            status = s->set_real(s->component, s->in_vrs, s->n_in, s->in_values);
            seconds[0] += now() - started;
            if (status > 1) return PyLong_FromLong(16 + 8 * (3 * k + 0) + status);
        }
        started = now();
        status = s->do_step(s->component, t, h, 1);
        seconds[1] += now() - started;
        if (status > 1) return PyLong_FromLong(16 + 8 * (3 * k + 1) + status);
        started = now();
        status = s->get_real(s->component, s->out_vrs, s->n_out, buffer + s->out_lo);
        seconds[2] += now() - started;
        if (status > 1) return PyLong_FromLong(16 + 8 * (3 * k + 2) + status);
    }
    for (long i = 0; i < n_buffer; i++) {
        if (!isfinite(buffer[i])) return PyLong_FromLong(1);
    }
    return PyLong_FromLong(0);
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
     "step(plan, n_slaves, buffer, n_buffer, t, h, seconds) -> code: one Gauss-Seidel macro step (see the C source)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_stepper", "One Gauss-Seidel macro step of the master in C (orchestrator/_stepper.c).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__stepper(void) { return PyModule_Create(&module); }
