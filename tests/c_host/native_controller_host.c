/* A C host for the controller FMU (FMI 2.0 co-simulation): no Python, no LD_PRELOAD for the native build
 * (tests/test_native_c_host.py, benchmarks/native_controller.py).
 *
 * usage: native_controller_host MODE key=value ...
 *
 * Keys every mode needs: dir=<unzipped FMU> model=<model identifier> guid=<GUID>
 *   vr=<output_feedback>,<kind>,<estimator_mode>,<R_c>,<altitude_deviation>,<u>,<altitude_valid>,<beta>,
 *      <nu>,<beta_unsaturated>     (value references, from the model description)
 * Optional: output_feedback=1 kind=lqg_ltr estimator=linear R_c=<Real, default: the FMU's start value>
 *   steps=200 h=0.05 exit=return|_exit (return: dlclose and return from main; _exit: what a pythonfmu
 *   FMU needs, whose library destructor must not run)
 *
 * Modes (every value printed with 17 significant digits):
 *   cycles   cycles=N times: dlopen, instantiate, setupExperiment, initialise, `steps` doSteps of h with
 *            the "decay" inputs, terminate, free, dlclose; one line per cycle:
 *            "cycle <i> <beta> <nu> <beta_unsaturated> unloaded=<0|1>" (1: dlopen RTLD_NOLOAD no longer
 *            finds the library after dlclose).
 *   multi    one library, instances=4 alive at once with R_c from rc=<comma list>, stepped interleaved
 *            (at step k the instances in a rotating order); one line per instance and step:
 *            "inst <i> <k> <beta> <nu>"; the instances are freed in reverse order.
 *   jitter   one instance, steps doSteps of h_k = h (1 + jitter r_k), r_k in [-1, 1) from a 64-bit LCG
 *            (seed=1), with the "sustained" inputs; the first trace=N steps as "trace <k> <h> <beta> <nu>";
 *            "rss <k> <resident pages> <bytes>" after 1,000, 10,000 and 100,000 steps (/proc/self/statm),
 *            "nonfinite <count of steps with a non-finite output>", "final <beta> <nu>",
 *            "time <microseconds per step of set inputs + doStep + get outputs>".
 *   time     timing for the benchmark: warmup=W untimed steps, then reps=R timed blocks of `steps` steps
 *            (jitter as above, jitter=0 for a fixed step) with the "sustained" inputs, each block's inputs
 *            and steps computed before it is timed; "us_per_step <rep> <value>" per block.
 * Every mode ends with "done" on stdout; with exit=return an atexit handler then prints "atexit: normal
 * exit" on stderr (it does not run after _exit).
 *
 * Inputs at step k (k = 0, 1, ...):
 *   decay      y = exp(-0.05 k) cos(0.2 k), u = 2 + 0.01 sin(0.1 k), valid = 1
 *   sustained  y = 0.3 sin(0.05 k) + 0.05 cos(0.9 k), u = 2 + 0.01 sin(0.1 k), valid = 0 when k % 50 == 49
 *
 * Exit status: 0 success, 2 usage, 3 loading, 4 an FMI call failed (the call is named on stderr).
 */
#define _GNU_SOURCE /* RTLD_NOLOAD */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "fmi2Functions.h"

/* ---- arguments ------------------------------------------------------------------------------------ */

static int g_argc;
static char **g_argv;

static const char *arg(const char *key, const char *fallback)
{
    size_t n = strlen(key);
    for (int i = 2; i < g_argc; i++)
        if (strncmp(g_argv[i], key, n) == 0 && g_argv[i][n] == '=') return g_argv[i] + n + 1;
    return fallback;
}

static long arg_long(const char *key, long fallback)
{
    const char *v = arg(key, NULL);
    return v ? strtol(v, NULL, 10) : fallback;
}

static double arg_double(const char *key, double fallback)
{
    const char *v = arg(key, NULL);
    return v ? strtod(v, NULL) : fallback;
}

/* ---- the FMU's functions ------------------------------------------------------------------------- */

typedef struct {
    void *lib;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_initialization_mode;
    fmi2ExitInitializationModeTYPE *exit_initialization_mode;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetRealTYPE *set_real;
    fmi2SetStringTYPE *set_string;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
} Fmu;

enum { VR_OUTPUT_FEEDBACK, VR_KIND, VR_ESTIMATOR_MODE, VR_R_C, VR_Y, VR_U, VR_VALID, VR_BETA, VR_NU, VR_BETA_UNSAT, N_VR };

typedef struct {
    char path[4096];
    char resources[4096];
    const char *guid;
    fmi2ValueReference vr[N_VR];
    int output_feedback;
    const char *kind;
    const char *estimator;
    int set_R_c;
    double R_c;
} Config;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s %d %s] ", name ? name : "", (int)status, category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

#define FAIL(...)                                                                                   \
    do {                                                                                            \
        fprintf(stderr, __VA_ARGS__);                                                               \
        fputc('\n', stderr);                                                                        \
        exit(4);                                                                                    \
    } while (0)

#define CHECK(call)                                                                                 \
    do {                                                                                            \
        fmi2Status s_ = (call);                                                                     \
        if (s_ != fmi2OK) FAIL("%s failed with status %d", #call, (int)s_);                         \
    } while (0)

#define LOAD(fmu, field, name)                                                                      \
    do {                                                                                            \
        *(void **)(&(fmu)->field) = dlsym((fmu)->lib, #name);                                       \
        if (!(fmu)->field) {                                                                        \
            fprintf(stderr, "missing symbol %s\n", #name);                                          \
            exit(3);                                                                                \
        }                                                                                           \
    } while (0)

static void load(Fmu *fmu, const Config *cfg)
{
    fmu->lib = dlopen(cfg->path, RTLD_NOW | RTLD_LOCAL);
    if (!fmu->lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        exit(3);
    }
    LOAD(fmu, instantiate, fmi2Instantiate);
    LOAD(fmu, setup_experiment, fmi2SetupExperiment);
    LOAD(fmu, enter_initialization_mode, fmi2EnterInitializationMode);
    LOAD(fmu, exit_initialization_mode, fmi2ExitInitializationMode);
    LOAD(fmu, set_integer, fmi2SetInteger);
    LOAD(fmu, set_real, fmi2SetReal);
    LOAD(fmu, set_string, fmi2SetString);
    LOAD(fmu, get_real, fmi2GetReal);
    LOAD(fmu, do_step, fmi2DoStep);
    LOAD(fmu, terminate, fmi2Terminate);
    LOAD(fmu, free_instance, fmi2FreeInstance);
}

/* Instantiate, set the parameters in Initialization Mode, exit it: an instance in Step Mode at t = 0. */
static fmi2Component start(const Fmu *fmu, const Config *cfg, const char *name, int set_R_c, double R_c)
{
    fmi2Component c = fmu->instantiate(name, fmi2CoSimulation, cfg->guid, cfg->resources, &callbacks, fmi2False,
                                       fmi2False);
    if (!c) FAIL("fmi2Instantiate failed");
    CHECK(fmu->setup_experiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(fmu->enter_initialization_mode(c));
    fmi2Integer of = cfg->output_feedback;
    CHECK(fmu->set_integer(c, &cfg->vr[VR_OUTPUT_FEEDBACK], 1, &of));
    fmi2ValueReference svr[2] = {cfg->vr[VR_KIND], cfg->vr[VR_ESTIMATOR_MODE]};
    fmi2String sval[2] = {cfg->kind, cfg->estimator};
    CHECK(fmu->set_string(c, svr, 2, sval));
    if (set_R_c) CHECK(fmu->set_real(c, &cfg->vr[VR_R_C], 1, &R_c));
    CHECK(fmu->exit_initialization_mode(c));
    return c;
}

/* ---- inputs ---------------------------------------------------------------------------------------- */

static void decay_inputs(long k, double in[3])
{
    in[0] = exp(-0.05 * (double)k) * cos(0.2 * (double)k);
    in[1] = 2.0 + 0.01 * sin(0.1 * (double)k);
    in[2] = 1.0;
}

static void sustained_inputs(long k, double in[3])
{
    in[0] = 0.3 * sin(0.05 * (double)k) + 0.05 * cos(0.9 * (double)k);
    in[1] = 2.0 + 0.01 * sin(0.1 * (double)k);
    in[2] = k % 50 == 49 ? 0.0 : 1.0;
}

/* r in [-1, 1): Knuth's MMIX LCG, the top 53 bits (the Python test computes the same numbers). */
static double next_uniform(uint64_t *state)
{
    *state = *state * 6364136223846793005ULL + 1442695040888963407ULL;
    return 2.0 * ((double)(*state >> 11) * 0x1.0p-53) - 1.0;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static long resident_pages(void)
{
    FILE *f = fopen("/proc/self/statm", "r");
    long size = 0, resident = -1;
    if (f) {
        if (fscanf(f, "%ld %ld", &size, &resident) != 2) resident = -1;
        fclose(f);
    }
    return resident;
}

/* One step: set the three inputs, doStep, get beta and nu. */
static void step(const Fmu *fmu, const Config *cfg, fmi2Component c, double t, double h, const double in[3],
                 double out[2])
{
    fmi2ValueReference vin[3] = {cfg->vr[VR_Y], cfg->vr[VR_U], cfg->vr[VR_VALID]};
    fmi2ValueReference vout[2] = {cfg->vr[VR_BETA], cfg->vr[VR_NU]};
    CHECK(fmu->set_real(c, vin, 3, in));
    fmi2Status s = fmu->do_step(c, t, h, fmi2True);
    if (s != fmi2OK) FAIL("fmi2DoStep(t=%.17g, h=%.17g) failed with status %d", t, h, (int)s);
    CHECK(fmu->get_real(c, vout, 2, out));
}

/* ---- modes ---------------------------------------------------------------------------------------- */

static void mode_cycles(const Config *cfg)
{
    long cycles = arg_long("cycles", 100), steps = arg_long("steps", 200);
    double h = arg_double("h", 0.05);
    for (long i = 0; i < cycles; i++) {
        Fmu fmu;
        load(&fmu, cfg);
        fmi2Component c = start(&fmu, cfg, "controller", cfg->set_R_c, cfg->R_c);
        double out[2] = {0.0, 0.0}, in[3], beta_unsaturated;
        for (long k = 0; k < steps; k++) {
            decay_inputs(k, in);
            step(&fmu, cfg, c, (double)k * h, h, in, out);
        }
        CHECK(fmu.get_real(c, &cfg->vr[VR_BETA_UNSAT], 1, &beta_unsaturated));
        CHECK(fmu.terminate(c));
        fmu.free_instance(c);
        if (dlclose(fmu.lib) != 0) FAIL("dlclose: %s", dlerror());
        void *still = dlopen(cfg->path, RTLD_NOW | RTLD_NOLOAD);
        int unloaded = still == NULL;
        if (still) dlclose(still);
        printf("cycle %ld %.17g %.17g %.17g unloaded=%d\n", i, out[0], out[1], beta_unsaturated, unloaded);
    }
}

#define MAX_INSTANCES 16

static void mode_multi(const Config *cfg)
{
    long n = arg_long("instances", 4), steps = arg_long("steps", 200);
    double h = arg_double("h", 0.05);
    if (n < 1 || n > MAX_INSTANCES) FAIL("instances=%ld: 1 to %d", n, MAX_INSTANCES);
    double rc[MAX_INSTANCES];
    const char *list = arg("rc", NULL);
    if (!list) FAIL("multi needs rc=<comma list>");
    for (long i = 0; i < n; i++) {
        char *end;
        rc[i] = strtod(list, &end);
        if (end == list) FAIL("rc= has fewer than %ld values", n);
        list = *end == ',' ? end + 1 : end;
    }
    Fmu fmu;
    load(&fmu, cfg);
    fmi2Component c[MAX_INSTANCES];
    for (long i = 0; i < n; i++) {
        char name[32];
        snprintf(name, sizeof name, "controller%ld", i);
        c[i] = start(&fmu, cfg, name, 1, rc[i]);
    }
    for (long k = 0; k < steps; k++) {
        double in[3], out[2];
        decay_inputs(k, in);
        for (long j = 0; j < n; j++) {
            long i = (j + k) % n; /* a rotating order: each instance runs between any two others' steps */
            step(&fmu, cfg, c[i], (double)k * h, h, in, out);
            printf("inst %ld %ld %.17g %.17g\n", i, k, out[0], out[1]);
        }
    }
    for (long i = n - 1; i >= 0; i--) {
        CHECK(fmu.terminate(c[i]));
        fmu.free_instance(c[i]);
    }
    if (dlclose(fmu.lib) != 0) FAIL("dlclose: %s", dlerror());
}

static void mode_jitter(const Config *cfg)
{
    long steps = arg_long("steps", 100000), trace = arg_long("trace", 0);
    double h0 = arg_double("h", 0.01), jitter = arg_double("jitter", 0.025);
    uint64_t rng = (uint64_t)arg_long("seed", 1);
    Fmu fmu;
    load(&fmu, cfg);
    fmi2Component c = start(&fmu, cfg, "controller", cfg->set_R_c, cfg->R_c);
    double t = 0.0, out[2] = {0.0, 0.0}, in[3], elapsed = 0.0;
    long nonfinite = 0;
    for (long k = 0; k < steps; k++) {
        double h = h0 * (1.0 + jitter * next_uniform(&rng));
        sustained_inputs(k, in);
        double t0 = now();
        step(&fmu, cfg, c, t, h, in, out);
        elapsed += now() - t0;
        t += h;
        if (!isfinite(out[0]) || !isfinite(out[1])) nonfinite++;
        if (k < trace) printf("trace %ld %.17g %.17g %.17g\n", k, h, out[0], out[1]);
        long done = k + 1;
        if (done == 1000 || done == 10000 || done == 100000 || done == steps) {
            long pages = resident_pages();
            printf("rss %ld %ld %ld\n", done, pages, pages * sysconf(_SC_PAGESIZE));
        }
    }
    printf("nonfinite %ld\n", nonfinite);
    printf("final %.17g %.17g\n", out[0], out[1]);
    printf("time %.6g\n", steps > 0 ? 1e6 * elapsed / (double)steps : 0.0);
    CHECK(fmu.terminate(c));
    fmu.free_instance(c);
    if (dlclose(fmu.lib) != 0) FAIL("dlclose: %s", dlerror());
}

static void mode_time(const Config *cfg)
{
    long steps = arg_long("steps", 10000), reps = arg_long("reps", 5), warmup = arg_long("warmup", 100);
    double h0 = arg_double("h", 0.01), jitter = arg_double("jitter", 0.0);
    uint64_t rng = (uint64_t)arg_long("seed", 1);
    long most = steps > warmup ? steps : warmup;
    double *in = malloc((size_t)most * 3 * sizeof(double)), *hs = malloc((size_t)most * sizeof(double));
    if (!in || !hs) FAIL("out of memory");
    Fmu fmu;
    load(&fmu, cfg);
    fmi2Component c = start(&fmu, cfg, "controller", cfg->set_R_c, cfg->R_c);
    double t = 0.0, out[2];
    long k = 0;
    for (long rep = -1; rep < reps; rep++) {
        long n = rep < 0 ? warmup : steps;
        /* the inputs and steps of the block first: the timed loop is set inputs + doStep + get outputs */
        for (long i = 0; i < n; i++) {
            hs[i] = jitter > 0.0 ? h0 * (1.0 + jitter * next_uniform(&rng)) : h0;
            sustained_inputs(k + i, in + 3 * i);
        }
        double t0 = now();
        for (long i = 0; i < n; i++) {
            step(&fmu, cfg, c, t, hs[i], in + 3 * i, out);
            t += hs[i];
        }
        double dt = now() - t0;
        k += n;
        if (!isfinite(out[0]) || !isfinite(out[1])) FAIL("non-finite output at step %ld", k);
        if (rep >= 0) printf("us_per_step %ld %.6g\n", rep, 1e6 * dt / (double)n);
        fflush(stdout);
    }
    free(in);
    free(hs);
    CHECK(fmu.terminate(c));
    fmu.free_instance(c);
    if (strcmp(arg("exit", "return"), "return") == 0 && dlclose(fmu.lib) != 0) FAIL("dlclose: %s", dlerror());
}

static void at_exit(void) { fprintf(stderr, "atexit: normal exit\n"); }

int main(int argc, char **argv)
{
    g_argc = argc;
    g_argv = argv;
    if (argc < 2) {
        fprintf(stderr, "usage: %s cycles|multi|jitter|time dir=... model=... guid=... vr=... [key=value ...]\n",
                argv[0]);
        return 2;
    }
    const char *mode = argv[1], *dir = arg("dir", NULL), *model = arg("model", NULL), *vr = arg("vr", NULL);
    Config cfg;
    memset(&cfg, 0, sizeof cfg);
    cfg.guid = arg("guid", NULL);
    if (!dir || !model || !cfg.guid || !vr) {
        fprintf(stderr, "dir=, model=, guid= and vr= are required\n");
        return 2;
    }
    for (int i = 0; i < N_VR; i++) {
        char *end;
        cfg.vr[i] = (fmi2ValueReference)strtoul(vr, &end, 10);
        if (end == vr) {
            fprintf(stderr, "vr= needs %d value references\n", N_VR);
            return 2;
        }
        vr = *end == ',' ? end + 1 : end;
    }
    snprintf(cfg.path, sizeof cfg.path, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(cfg.resources, sizeof cfg.resources, "file://%s/resources", dir);
    cfg.output_feedback = (int)arg_long("output_feedback", 1);
    cfg.kind = arg("kind", "lqg_ltr");
    cfg.estimator = arg("estimator", "linear");
    cfg.set_R_c = arg("R_c", NULL) != NULL;
    cfg.R_c = arg_double("R_c", 0.0);
    int normal_exit = strcmp(arg("exit", "return"), "return") == 0;
    if (normal_exit) atexit(at_exit);

    if (strcmp(mode, "cycles") == 0)
        mode_cycles(&cfg);
    else if (strcmp(mode, "multi") == 0)
        mode_multi(&cfg);
    else if (strcmp(mode, "jitter") == 0)
        mode_jitter(&cfg);
    else if (strcmp(mode, "time") == 0)
        mode_time(&cfg);
    else {
        fprintf(stderr, "unknown mode %s\n", mode);
        return 2;
    }
    printf("done\n");
    fflush(stdout);
    fflush(stderr);
    if (!normal_exit) _exit(0); /* a pythonfmu FMU: skip its library destructor (tests/test_c_host.py) */
    return 0;
}
