/*
 * orchestrator._stepper: the Gauss-Seidel macro steps of the master in C.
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
 *   One macro step [t, t + h].
 *   plan, buffer, seconds: addresses (ints) of the _StepperSlave array, the
 *   double buffer and 3 doubles accumulating the wall time (s) spent in
 *   fmi2SetReal, fmi2DoStep and fmi2GetReal.
 *   code 0: done, every buffer value finite; 1: done, a NaN or Inf in the
 *   buffer; >= 16: slave k refused call c (0 set, 1 doStep, 2 get) with FMI
 *   status s: code = 16 + 8 * (3 k + c) + s.
 *
 * run(plan, h, n_steps, every, k_first, k_stop, rows, max_rows, trace) -> (code, k, n_rows)
 *   Macro steps k_first, k_first + 1, ... at t = k h, each as step() does,
 *   and what orchestrator.master._cosimulate did in Python after each one
 *   (about 2 us per step there): a step k + 1 is healthy when every value is
 *   finite, the altitude and u > 0; its row (t = (k + 1) h, then the recorded
 *   buffer slots) goes to rows[n_rows] when k + 1 is a multiple of every,
 *   the last step n_steps, or unhealthy.  Stops after step k_stop - 1, after
 *   an unhealthy step (code 1, its row last), at a refusal (code >= 16 as
 *   above, k the refused step, no row), or when max_rows rows are written
 *   (code 0).  k: the next step to run.  plan: address of a _StepperRun;
 *   rows: a C-contiguous float64 array (max_rows, 1 + n_record); trace: None
 *   or (k_stop - k_first, 4) float64, per step its start (CLOCK_MONOTONIC,
 *   time.perf_counter's clock on Linux) and its seconds in fmi2SetReal,
 *   fmi2DoStep and fmi2GetReal; the plan's seconds sum those only when traced.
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

/* One macro step; returns 0 (every buffer value finite), 1 (a NaN or Inf) or the refusal code >= 16.
 * seconds: NULL, or where the time inside each of the three functions is summed.  Timed only when asked
 * for: the 18 clock reads of a step of three FMUs were 0.6 us of the 3.3 us of a step over the native FMUs. */
static long macro_step(slave_t* plan, long n_slaves, double* buffer, long n_buffer, double t, double h,
                       double* seconds)
{
    for (long k = 0; k < n_slaves; k++) {
        slave_t* s = &plan[k];
        double started = 0.0;
        int status;
        if (s->n_in) {
            for (size_t i = 0; i < s->n_in; i++) s->in_values[i] = buffer[s->in_src[i]];
            if (seconds) started = now();
            status = s->set_real(s->component, s->in_vrs, s->n_in, s->in_values);
            if (seconds) seconds[0] += now() - started;
            if (status > 1) return 16 + 8 * (3 * k + 0) + status;
        }
        if (seconds) started = now();
        status = s->do_step(s->component, t, h, 1);
        if (seconds) seconds[1] += now() - started;
        if (status > 1) return 16 + 8 * (3 * k + 1) + status;
        if (seconds) started = now();
        status = s->get_real(s->component, s->out_vrs, s->n_out, buffer + s->out_lo);
        if (seconds) seconds[2] += now() - started;
        if (status > 1) return 16 + 8 * (3 * k + 2) + status;
    }
    for (long i = 0; i < n_buffer; i++) {
        if (!isfinite(buffer[i])) return 1;
    }
    return 0;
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
    return PyLong_FromLong(macro_step(plan, n_slaves, buffer, n_buffer, t, h, seconds));
}

/* Layout mirrored by orchestrator.master._StepperRun: what run() records and checks after each step. */
typedef struct {
    slave_t* plan;
    long n_slaves;
    double* buffer;
    long n_buffer;
    double* seconds;
    const long* record_slots;  /* buffer index of each recorded column after time */
    long n_record;
    long altitude_slot;
    long u_slot;
} run_t;

static PyObject* run(PyObject* self, PyObject* const* args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError,
                        "run(plan, h, n_steps, every, k_first, k_stop, rows, max_rows, trace) takes 9 arguments");
        return NULL;
    }
    run_t* r = (run_t*)PyLong_AsVoidPtr(args[0]);
    double h = PyFloat_AsDouble(args[1]);
    long n_steps = PyLong_AsLong(args[2]);
    long every = PyLong_AsLong(args[3]);
    long k_first = PyLong_AsLong(args[4]);
    long k_stop = PyLong_AsLong(args[5]);
    double* rows = (double*)PyLong_AsVoidPtr(args[6]);
    long max_rows = PyLong_AsLong(args[7]);
    double* trace = args[8] == Py_None ? NULL : (double*)PyLong_AsVoidPtr(args[8]);
    if (PyErr_Occurred()) return NULL;
    if (!r || !r->plan || !r->buffer || !r->seconds || !rows || every < 1 || max_rows < 1) {
        PyErr_SetString(PyExc_ValueError, "run: null plan, buffer, seconds or rows address, or every/max_rows < 1");
        return NULL;
    }
    long width = 1 + r->n_record, n_rows = 0, k = k_first, code = 0;
    while (k < k_stop) {
        double started = trace ? now() : 0.0;
        double before[3] = {r->seconds[0], r->seconds[1], r->seconds[2]};
        code = macro_step(r->plan, r->n_slaves, r->buffer, r->n_buffer, (double)k * h, h, trace ? r->seconds : NULL);
        if (trace) {
            double* entry = trace + 4 * (k - k_first);
            entry[0] = started;
            for (int c = 0; c < 3; c++) entry[1 + c] = r->seconds[c] - before[c];
        }
        if (code >= 16) break;  /* k: the refused step */
        k++;
        int healthy = code == 0 && r->buffer[r->altitude_slot] > 0.0 && r->buffer[r->u_slot] > 0.0;
        if (k % every == 0 || k == n_steps || !healthy) {
            double* row = rows + n_rows * width;
            row[0] = (double)k * h;
            for (long i = 0; i < r->n_record; i++) row[1 + i] = r->buffer[r->record_slots[i]];
            n_rows++;
        }
        if (!healthy) {
            code = 1;
            break;
        }
        if (n_rows == max_rows) break;
    }
    return Py_BuildValue("(lll)", code, k, n_rows);
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
     "step(plan, n_slaves, buffer, n_buffer, t, h, seconds) -> code: one Gauss-Seidel macro step (see the C source)"},
    {"run", (PyCFunction)(void (*)(void))run, METH_FASTCALL,
     "run(plan, h, n_steps, every, k_first, k_stop, rows, max_rows, trace) -> (code, k, n_rows): steps k_first.. "
     "recording rows (see the C source)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_stepper", "One Gauss-Seidel macro step of the master in C (orchestrator/_stepper.c).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__stepper(void) { return PyModule_Create(&module); }
