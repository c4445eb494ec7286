/*
 * model.c of the native plant.fmu: auv_cosim.plant.Plant in C.
 *
 * exitInitializationMode is Plant.__init__ (through parameters.make_plant): the plant and vehicle
 * parameters are checked in the library's order with its messages, the floor profile is built (a
 * CSV floor's file read, its spline computed), both generators seeded, the vehicle placed at
 * x = 0 at the altitude y_d + altitude_offset by Brent's method (scipy's brentq, iterate for
 * iterate), then the first observation and measurement.  doStep is Plant.step: beta saturated, RK4
 * over the step on the fixed internal step, the plant's time, the dropout process, the geometry
 * (closest point, y, theta*, f), the altimeter return (noise, then faults).
 */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "auv_text.h"
#include "model.h"

#if STRING_CAPACITY != AUV_PATH_CAPACITY
#error "the spline table's path capacity must be the plant's STRING_CAPACITY"
#endif

#define WHY 1024

static AuvVehicle vehicle_of(const ModelVariables *v)
{
    AuvVehicle p;
#define COPY(name) p.name = v->name;
    AUV_VEHICLE_FIELDS(COPY)
#undef COPY
    return p;
}

void model_reset(ModelInstance *m)
{
    memset(&m->data.h, 0, sizeof m->data.h);
    auv_ziggurat_init(&m->scratch.ziggurat);
    /* the spline table stays: it is read again at every exitInitializationMode */
}

/* ---- checks: PlantConfig.validate, VehicleParams.validate ---------------------------------------- */

static int refuse_value(char *why, const char *what, const char *name, double value, const char *rule)
{
    char r[AUV_REPR_DOUBLE];
    snprintf(why, WHY, "%s parameter %s=%s %s", what, name, auv_repr_double(value, r), rule);
    return 1;
}

/* the float fields of PlantConfig in their order (_PlantCoreConfig's, then AltimeterFaultConfig's) */
#define PLANT_FLOATS(X)                                                                                       \
    X(u0) X(theta_c0) X(y_d) X(altitude_offset) X(noise_std) X(internal_step) X(slope) X(curvature)            \
    X(length_scale) X(period) X(amplitude) X(mean_slope) X(z0) X(rough_rms) X(rough_wavelength)                \
    X(altimeter_sample_period) X(max_range) X(dropout_rate) X(dropout_mean_duration) X(dropout_start)          \
    X(dropout_duration) X(outlier_probability) X(outlier_magnitude)

static int validate_plant(const ModelVariables *v, char *why)
{
#define FINITE(name) \
    if (!isfinite(v->name)) return refuse_value(why, "plant", #name, v->name, "must be finite");
    PLANT_FLOATS(FINITE)
#undef FINITE
#define POSITIVE(name) \
    if (v->name <= 0.0) return refuse_value(why, "plant", #name, v->name, "must be > 0");
    POSITIVE(u0) POSITIVE(y_d) POSITIVE(internal_step)
#undef POSITIVE
    if (v->noise_std < 0.0) return refuse_value(why, "plant", "noise_std", v->noise_std, "must be >= 0");
    if (v->seed < 0) {
        snprintf(why, WHY, "plant parameter seed=%d must be >= 0", (int)v->seed);
        return 1;
    }
    if (v->rough_seed < 0) {
        snprintf(why, WHY, "plant parameter rough_seed=%d must be >= 0", (int)v->rough_seed);
        return 1;
    }
    /* validate_faults */
#define OFF_OR_POSITIVE(name) \
    if (!(isfinite(v->name) && v->name >= 0.0)) return refuse_value(why, "plant", #name, v->name, "must be >= 0 (0: off)");
    OFF_OR_POSITIVE(altimeter_sample_period) OFF_OR_POSITIVE(max_range) OFF_OR_POSITIVE(dropout_rate)
    OFF_OR_POSITIVE(dropout_start) OFF_OR_POSITIVE(dropout_duration) OFF_OR_POSITIVE(outlier_magnitude)
#undef OFF_OR_POSITIVE
    if (!(isfinite(v->dropout_mean_duration) && v->dropout_mean_duration > 0.0))
        return refuse_value(why, "plant", "dropout_mean_duration", v->dropout_mean_duration, "must be > 0 s");
    if (!(0.0 <= v->outlier_probability && v->outlier_probability <= 1.0))
        return refuse_value(why, "plant", "outlier_probability", v->outlier_probability, "must be in [0, 1]");
    if (v->fault_seed < 0) {
        snprintf(why, WHY, "plant parameter fault_seed=%d must be an integer >= 0", (int)v->fault_seed);
        return 1;
    }
    return 0;
}

static int validate_vehicle(const AuvVehicle *p, char *why)
{
#define POSITIVE(name) \
    if (!(isfinite(p->name) && p->name > 0.0)) return refuse_value(why, "vehicle", #name, p->name, "must be > 0");
    POSITIVE(m) POSITIVE(I_yy) POSITIVE(rho) POSITIVE(c_w) POSITIVE(b_w) POSITIVE(D_p) POSITIVE(beta_max)
    POSITIVE(volume)
#undef POSITIVE
#define FINITE(name) \
    if (!isfinite(p->name)) return refuse_value(why, "vehicle", #name, p->name, "must be finite");
    AUV_VEHICLE_FIELDS(FINITE)
#undef FINITE
    if (p->coriolis_sign != 1.0 && p->coriolis_sign != -1.0)
        return refuse_value(why, "vehicle", "coriolis_sign", p->coriolis_sign, "must be +1 or -1");
#define SWITCH(name) \
    if (p->name != 0.0 && p->name != 1.0) return refuse_value(why, "vehicle", #name, p->name, "must be 0 or 1");
    SWITCH(crossflow_abs) SWITCH(wing_moment_printed) SWITCH(propeller_pitch_moment)
#undef SWITCH
    return auv_vehicle_validate(p, why, WHY); /* the singular inertia matrix */
}

/* ---- the plant ------------------------------------------------------------------------------------- */

typedef struct {
    ModelInstance *m;
    ModelHidden *h;
    AuvFloor *floor;
} Plant;

static void set_floor(Plant *pl)
{
    pl->floor->profile = &pl->h->profile;
    pl->floor->spline = &pl->m->scratch.spline;
    pl->floor->error = AUV_MATH_OK;
}

/* altimeter_reading(profile, 0.0, z_c, 0.0, 0.0).altitude - target: the function of the placement */
static double altitude_error(Plant *pl, double z_c, double target)
{
    return auv_altimeter_reading(pl->floor, 0.0, z_c, 0.0, 0.0, 0, 0.0).altitude - target;
}

/* scipy.optimize.brentq (scipy/optimize/Zeros/brentq.c): the same iterates; 0, or 1 if it does not
 * converge in `iterations` (RuntimeError). */
static int brentq(Plant *pl, double target, double xa, double xb, double xtol, double rtol, int iterations,
                  double *root)
{
    double xpre = xa, xcur = xb, xblk = 0.0, fpre, fcur, fblk = 0.0, spre = 0.0, scur = 0.0;
    fpre = altitude_error(pl, xpre, target);
    fcur = altitude_error(pl, xcur, target);
    if (fpre == 0.0) {
        *root = xpre;
        return 0;
    }
    if (fcur == 0.0) {
        *root = xcur;
        return 0;
    }
    if (signbit(fpre) == signbit(fcur)) return 1;
    for (int i = 0; i < iterations; i++) {
        if (fpre != 0.0 && fcur != 0.0 && signbit(fpre) != signbit(fcur)) {
            xblk = xpre;
            fblk = fpre;
            spre = scur = xcur - xpre;
        }
        if (fabs(fblk) < fabs(fcur)) {
            xpre = xcur;
            xcur = xblk;
            xblk = xpre;
            fpre = fcur;
            fcur = fblk;
            fblk = fpre;
        }
        double delta = (xtol + rtol * fabs(xcur)) / 2.0;
        double sbis = (xblk - xcur) / 2.0;
        if (fcur == 0.0 || fabs(sbis) < delta) {
            *root = xcur;
            return 0;
        }
        if (fabs(spre) > delta && fabs(fcur) < fabs(fpre)) {
            double stry;
            if (xpre == xblk) { /* interpolate */
                stry = -fcur * (xcur - xpre) / (fcur - fpre);
            } else { /* extrapolate */
                double dpre = (fpre - fcur) / (xpre - xcur);
                double dblk = (fblk - fcur) / (xblk - xcur);
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre));
            }
            double limit = 3.0 * fabs(sbis) - delta;
            if (2.0 * fabs(stry) < (fabs(spre) < limit ? fabs(spre) : limit)) { /* good short step */
                spre = scur;
                scur = stry;
            } else { /* bisect */
                spre = sbis;
                scur = sbis;
            }
        } else {
            spre = sbis;
            scur = sbis;
        }
        xpre = xcur;
        fpre = fcur;
        if (fabs(scur) > delta) xcur += scur;
        else xcur += sbis > 0.0 ? delta : -delta;
        fcur = altitude_error(pl, xcur, target);
    }
    *root = xcur;
    return 1;
}

/* Plant._initial_state: z_c of the vehicle at x = 0 at the altitude y_d + altitude_offset. */
static int initial_state(Plant *pl, char *why)
{
    ModelVariables *v = &pl->m->data.v;
    ModelHidden *h = pl->h;
    double target = v->y_d + v->altitude_offset;
    double z_floor = auv_profile_z(&h->profile, pl->floor->spline, 0.0);
    double span = fabs(target) + 1.0;
    while (altitude_error(pl, z_floor - span, target) * altitude_error(pl, z_floor + span, target) > 0.0) {
        span *= 2.0;
        if (span > 1e6) {
            char r[AUV_REPR_DOUBLE];
            snprintf(why, WHY, "cannot place the vehicle at altitude %s m above the floor", auv_repr_double(target, r));
            return 1;
        }
    }
    double z_c = 0.0;
    int failed = brentq(pl, target, z_floor - span, z_floor + span, 1e-12, 4.0 * DBL_EPSILON, 100, &z_c);
    if (pl->floor->error) {
        snprintf(why, WHY, "%s", auv_math_error_text(pl->floor->error));
        return 1;
    }
    if (failed) {
        char r[AUV_REPR_DOUBLE];
        snprintf(why, WHY, "Failed to converge after 100 iterations, value is %s", auv_repr_double(z_c, r));
        return 1;
    }
    double s[6] = {v->u0, 0.0, 0.0, 0.0, z_c, v->theta_c0};
    memcpy(h->state, s, sizeof s);
    return 0;
}

/* Plant._observe: the exact geometry outputs of the current state. */
static int observe(Plant *pl)
{
    ModelVariables *v = &pl->m->data.v;
    ModelHidden *h = pl->h;
    double u = h->state[0], w = h->state[1], q = h->state[2], x_c = h->state[3], z_c = h->state[4];
    double th = h->state[5];
    if (isinf(th)) pl->floor->error = AUV_MATH_DOMAIN; /* math.sin */
    double st = sin(th), ct = cos(th);
    AuvReading r = auv_altimeter_reading(pl->floor, x_c, z_c, u * ct + w * st, -u * st + w * ct, h->has_closest,
                                         h->closest_x);
    if (pl->floor->error) return 1;
    h->closest_x = r.closest_x;
    h->has_closest = 1;
    v->altitude = r.altitude;
    v->altitude_error = r.altitude - v->y_d;
    v->theta_star = r.theta_star;
    v->f = r.f;
    v->floor_z = r.floor_z;
    v->theta = th - r.theta_star;
    v->u = u, v->w = w, v->q = q, v->x_c = x_c, v->z_c = z_c, v->theta_c = th;
    return 0;
}

/* Plant._measure: the altimeter return at this communication point (noise, then faults). */
static int measure(Plant *pl)
{
    ModelVariables *v = &pl->m->data.v;
    ModelHidden *h = pl->h;
    int instant = auv_faults_is_sample_instant(&h->fault_config, &h->faults, h->time, &pl->floor->error);
    if (instant < 0) return 1;
    if (!instant) {
        v->altitude_valid = 0.0; /* sample and hold */
        return 0;
    }
    double noise = v->noise_std > 0.0 ? v->noise_std * auv_standard_normal(&h->noise, &pl->m->scratch.ziggurat) : 0.0;
    double measured;
    if (auv_faults_corrupt(&h->fault_config, &h->faults, h->time, v->altitude, v->altitude + noise, &measured)) {
        v->altitude_deviation = measured - v->y_d;
        v->altitude_valid = 1.0;
    } else {
        v->altitude_valid = 0.0;
    }
    return 0;
}

/* Plant.__init__ into m->data.h and the outputs; read_file: the CSV floor may be read. */
static int build(ModelInstance *m, int read_file, char *why)
{
    ModelVariables *v = &m->data.v;
    ModelHidden *h = &m->data.h;
    memset(h, 0, sizeof *h);
    if (validate_plant(v, why)) return 1;
    AuvVehicle vehicle = vehicle_of(v);
    if (validate_vehicle(&vehicle, why)) return 1;
    auv_dynamics_init(&vehicle, &h->dynamics);
    AuvSeabedParams seabed = {v->seabed_kind, v->slope, v->curvature, v->length_scale, v->period, v->u0,
                              v->amplitude, v->mean_slope, v->z0, v->rough_rms, v->rough_wavelength,
                              (long)v->rough_seed, v->csv_path};
    if (auv_make_profile(&seabed, &h->profile, &m->scratch.spline, read_file, why)) return 1;
    auv_pcg64_seed(&h->noise, (uint64_t)v->seed);
    auv_faults_init(&h->fault_config, &h->faults, v->altimeter_sample_period, v->max_range, v->dropout_rate,
                    v->dropout_mean_duration, v->dropout_start, v->dropout_duration, v->outlier_probability,
                    v->outlier_magnitude, (long)v->fault_seed);
    h->time = 0.0;
    h->has_closest = 0;
    Plant pl = {m, h, &m->scratch.floor};
    set_floor(&pl);
    if (initial_state(&pl, why)) return 1;
    v->altitude_deviation = 0.0;
    v->altitude_valid = 0.0;
    if (observe(&pl) || measure(&pl)) {
        snprintf(why, WHY, "%s", auv_math_error_text(pl.floor->error));
        return 1;
    }
    h->initialized = 1;
    return 0;
}

void model_calculate_initial(ModelInstance *m)
{
    /* the outputs of the plant at the parameters set so far; a CSV floor only if its file was read
     * before (no file is read here); otherwise (or for invalid parameters) the outputs stay */
    ModelVariables saved_v = m->data.v;
    char why[WHY];
    if (build(m, 0, why)) m->data.v = saved_v;
    memset(&m->data.h, 0, sizeof m->data.h); /* exitInitializationMode builds the plant afresh */
}

Status model_exit_initialization(ModelInstance *m)
{
    char why[WHY];
    model_reset(m);
    if (build(m, 1, why)) {
        memset(&m->data.h, 0, sizeof m->data.h);
        model_error(m, "invalid parameter: %s", why);
        return Error;
    }
    return OK;
}

Status model_do_step(ModelInstance *m, double step)
{
    ModelVariables *v = &m->data.v;
    ModelHidden *h = &m->data.h;
    char t[AUV_REPR_DOUBLE];
    if (!h->initialized) {
        model_error(m, "doStep before a successful initialization");
        return Error;
    }
    const AuvSpline *spline = &m->scratch.spline;
    if (h->profile.kind == AUV_SEABED_CSV && (!spline->loaded || strcmp(spline->path, v->csv_path) != 0)) {
        model_error(m, "step at t=%s s refused: the FMU state's floor csv_path='%.300s' is not the file this instance "
                       "read at initialisation ('%.300s'); re-initialise (reset, set csv_path, initialise) to use it",
                    auv_repr_double(m->time, t), v->csv_path, spline->loaded ? spline->path : "");
        return Error;
    }
    Plant pl = {m, h, &m->scratch.floor};
    set_floor(&pl);
    double beta = auv_saturate(v->beta, v->beta_max);
    if (auv_integrate(&h->dynamics, h->state, beta, v->nu, step, v->internal_step)) {
        model_error(m, "step at t=%s s refused: the communication step %.17g s is too many internal steps of %.17g s",
                    auv_repr_double(m->time, t), step, v->internal_step);
        return Error;
    }
    h->time += step;
    auv_faults_advance(&h->fault_config, &h->faults, &m->scratch.ziggurat, h->time, step);
    if (observe(&pl) || measure(&pl)) {
        model_error(m, "step at t=%s s refused: %s", auv_repr_double(m->time, t),
                    auv_math_error_text(pl.floor->error));
        return Error;
    }
    return OK;
}

int model_validate_hidden(const ModelData *d)
{
    const ModelHidden *h = &d->h;
    const ModelVariables *v = &d->v;
    if (h->initialized != 0 && h->initialized != 1) return 0;
    if (!h->initialized) return 1; /* nothing of the hidden state is used before the initialisation */
    if (h->has_closest != 0 && h->has_closest != 1) return 0;
    for (int i = 0; i < 6; i++)
        if (!isfinite(h->state[i])) return 0;
    if (!isfinite(h->closest_x) || !isfinite(h->time) || !auv_pcg64_valid(&h->noise)) return 0;
    if (!auv_faults_valid(&h->fault_config, &h->faults) || !auv_dynamics_valid(&h->dynamics) ||
        !auv_profile_valid(&h->profile))
        return 0;
    /* the parameters the step reads directly */
    return isfinite(v->internal_step) && v->internal_step > 0.0 && isfinite(v->beta_max) && v->beta_max > 0.0 &&
           isfinite(v->noise_std) && v->noise_std >= 0.0 && isfinite(v->y_d);
}
