/*
 * auv_altimeter.c: closest floor point, altitude, theta* and f as auv_cosim/altimeter.py computes them
 * (auv_altimeter.h).
 */
#include <float.h>
#include <math.h>

#include "auv_altimeter.h"

#define SCAN_PER_RADIUS 4 /* _SCAN_PER_RADIUS */

const char *auv_math_error_text(int error)
{
    switch (error) {
    case AUV_MATH_DOMAIN: return "math domain error";
    case AUV_MATH_NAN_TO_INT: return "cannot convert float NaN to integer";
    case AUV_MATH_INF_TO_INT: return "cannot convert float infinity to integer";
    case AUV_MATH_INDEX: return "tuple index out of range";
    default: return "";
    }
}

static void flag(AuvFloor *f, int error)
{
    if (!f->error) f->error = error;
}

void auv_floor_eval(AuvFloor *f, double x, double out[3])
{
    const AuvProfile *p = f->profile;
    /* Python's math.sin and math.cos refuse an infinite argument; the spline's bisection an x = NaN */
    if (p->kind == AUV_SEABED_SINUSOID && isinf(p->k * x)) flag(f, AUV_MATH_DOMAIN);
    if (p->kind == AUV_SEABED_RANDOM)
        for (int i = 0; i < AUV_ROUGH_COMPONENTS; i++)
            if (isinf(p->k_i[i] * x + p->phi[i])) flag(f, AUV_MATH_DOMAIN);
    if (p->kind == AUV_SEABED_CSV && isnan(x)) flag(f, AUV_MATH_INDEX);
    auv_profile_eval(p, f->spline, x, out);
}

/* ---- math.hypot ---------------------------------------------------------------------------------- */

/* Exact product x y = hi + lo (Dekker's splitting; the same pair as fma gives). */
static void two_product(double x, double y, double *hi, double *lo)
{
    const double split = 134217729.0; /* 2^27 + 1 */
    double tx = x * split, ty = y * split;
    double xh = tx - (tx - x), xl = x - xh;
    double yh = ty - (ty - y), yl = y - yh;
    double p = x * y;
    *hi = p;
    *lo = ((xh * yh - p) + xh * yl + xl * yh) + xl * yl;
}

/* Exact sum a + b = hi + lo for |a| >= |b|. */
static void fast_two_sum(double a, double b, double *hi, double *lo)
{
    double s = a + b;
    *hi = s;
    *lo = (a - s) + b;
}

static double norm(const double v[2], double max)
{
    /* CPython's vector_norm: scale by a power of two so the largest is in [0.5, 1), sum the squares
     * with their exact rounding errors kept aside, one square root, one Newton correction. */
    int e;
    frexp(max, &e);
    if (e < -1023) { /* subnormal: scale up first */
        double w[2] = {v[0] / DBL_MIN, v[1] / DBL_MIN};
        return DBL_MIN * norm(w, max / DBL_MIN);
    }
    double scale = ldexp(1.0, -e), csum = 1.0, frac1 = 0.0, frac2 = 0.0, hi, lo, s_hi, s_lo;
    for (int i = 0; i < 2; i++) {
        double x = v[i] * scale;
        two_product(x, x, &hi, &lo);
        fast_two_sum(csum, hi, &s_hi, &s_lo);
        csum = s_hi;
        frac1 += lo;
        frac2 += s_lo;
    }
    double h = sqrt(csum - 1.0 + (frac1 + frac2));
    two_product(-h, h, &hi, &lo);
    fast_two_sum(csum, hi, &s_hi, &s_lo);
    csum = s_hi;
    frac1 += lo;
    frac2 += s_lo;
    double x = csum - 1.0 + (frac1 + frac2);
    h += x / (2.0 * h);
    return h / scale;
}

double auv_py_hypot(double x, double y)
{
    double v[2] = {fabs(x), fabs(y)};
    double max = 0.0;
    int found_nan = isnan(v[0]) || isnan(v[1]);
    for (int i = 0; i < 2; i++)
        if (v[i] > max) max = v[i];
    if (isinf(max)) return max;
    if (found_nan) return NAN;
    if (max == 0.0) return max;
    return norm(v, max);
}

/* ---- closest point ------------------------------------------------------------------------------- */

typedef struct {
    double s, z, dz, d2z, d2;
} Foot;

/* _newton: safeguarded Newton from s; the local minimum's (s, z*, z*', z*'', D^2) */
static Foot newton(AuvFloor *f, double x_c, double z_c, double s, double tol)
{
    double e[3];
    auv_floor_eval(f, s, e);
    double z = e[0], dz = e[1], d2z = e[2];
    double ex = s - x_c, ez = z - z_c;
    double d2 = ex * ex + ez * ez;
    /* the global minimiser lies within sqrt(D^2(s)) of x_c: no step needs to be longer than twice that */
    double max_step = 2.0 * sqrt(d2) + 1.0;
    for (int iteration = 0; iteration < 100; iteration++) {
        double g = ex + ez * dz;
        double slope2 = 1.0 + dz * dz;
        double gp = slope2 + ez * d2z;
        if (gp <= 1e-9 * slope2) gp = slope2; /* beyond the centre of curvature: Gauss-Newton */
        double step = -g / gp;
        if (step > max_step) step = max_step;
        else if (step < -max_step) step = -max_step;
        double s_new = s, z_n = z, dz_n = dz, d2z_n = d2z, ex_n = ex, ez_n = ez, d2_new = d2;
        int accepted = 0;
        for (int halving = 0; halving < 60; halving++) {
            s_new = s + step;
            auv_floor_eval(f, s_new, e);
            z_n = e[0], dz_n = e[1], d2z_n = e[2];
            ex_n = s_new - x_c, ez_n = z_n - z_c;
            d2_new = ex_n * ex_n + ez_n * ez_n;
            /* near the minimum D^2 is flat to rounding: a short step is taken without the test */
            if (d2_new <= d2 || fabs(step) <= 1e-7 * (1.0 + fabs(s))) {
                accepted = 1;
                break;
            }
            step *= 0.5;
        }
        if (!accepted) break;
        s = s_new, z = z_n, dz = dz_n, d2z = d2z_n, ex = ex_n, ez = ez_n, d2 = d2_new;
        if (fabs(step) <= tol * (1.0 + fabs(s))) break;
    }
    Foot out = {s, z, dz, d2z, d2};
    return out;
}

/* math.ceil(value) as a number (Python would raise for NaN and infinity: flagged) */
static double py_ceil(AuvFloor *f, double value)
{
    if (isnan(value)) flag(f, AUV_MATH_NAN_TO_INT);
    else if (isinf(value)) flag(f, AUV_MATH_INF_TO_INT);
    return ceil(value);
}

/* _closest */
static Foot closest(AuvFloor *f, double x_c, double z_c, int has_s0, double s0, double tol)
{
    const AuvProfile *p = f->profile;
    double e[3];
    if (p->kind == AUV_SEABED_LINE) { /* InclinedLine.closest: closed form */
        double s = auv_line_closest(p, x_c, z_c);
        auv_floor_eval(f, s, e);
        double ex = s - x_c, ez = e[0] - z_c;
        Foot out = {s, e[0], e[1], e[2], ex * ex + ez * ez};
        return out;
    }
    Foot best = newton(f, x_c, z_c, has_s0 ? s0 : x_c, tol);
    double kappa = p->curvature_bound;
    double d = sqrt(best.d2);
    if (2.0 * d * kappa < 1.0) return best;
    /* Fallback: sample the window that holds the global minimiser and refine the sampled local minima of
     * D that can beat the best one: D changes by at most h sqrt(1 + z*'^2) between samples h apart. */
    double radius = kappa > 0.0 ? 1.0 / kappa : INFINITY;
    double samples = py_ceil(f, 2.0 * d / radius * SCAN_PER_RADIUS);
    if (f->error) return best;
    if (!(samples >= 8.0)) samples = 8.0; /* max(8, .) */
    if (samples > AUV_SCAN_MAX) samples = AUV_SCAN_MAX;
    int n = (int)samples + 1;
    double lo = x_c - d, h = 2.0 * d / (double)(n - 1);
    for (int i = 0; i < n; i++) {
        double s = lo + (double)i * h;
        auv_floor_eval(f, s, e);
        f->dist[i] = auv_py_hypot(s - x_c, e[0] - z_c);
        f->margin[i] = 1.5 * h * sqrt(1.0 + e[1] * e[1]);
    }
    double best_d = d;
    for (int i = 0; i < n; i++) {
        double here = f->dist[i];
        if (here - f->margin[i] >= best_d) continue;
        if ((i == 0 || f->dist[i - 1] >= here) && (i == n - 1 || f->dist[i + 1] >= here) &&
            fabs(lo + (double)i * h - best.s) > h) {
            Foot candidate = newton(f, x_c, z_c, lo + (double)i * h, tol);
            if (candidate.d2 < best.d2) {
                best = candidate;
                best_d = sqrt(candidate.d2);
            }
        }
    }
    return best;
}

AuvReading auv_altimeter_reading(AuvFloor *f, double x_c, double z_c, double x_dot, double z_dot, int has_s0,
                                 double s0)
{
    Foot c = closest(f, x_c, z_c, has_s0, s0, 1e-12);
    double dist = sqrt(c.d2);
    AuvReading r;
    r.altitude = c.z >= z_c ? dist : -dist;
    double slope2 = 1.0 + c.dz * c.dz;
    r.f = 0.0;
    if (c.d2z != 0.0) {
        double gp = slope2 + (c.z - z_c) * c.d2z;
        if (gp > 1e-12) r.f = c.d2z / slope2 * (x_dot + c.dz * z_dot) / gp;
    }
    if (c.s == x_c) {
        r.floor_z = c.z;
    } else {
        /* profile.z(x_c) */
        const AuvProfile *p = f->profile;
        if (p->kind == AUV_SEABED_SINUSOID && isinf(p->k * x_c)) flag(f, AUV_MATH_DOMAIN);
        if (p->kind == AUV_SEABED_RANDOM || p->kind == AUV_SEABED_CSV) {
            double e[3];
            auv_floor_eval(f, x_c, e);
            r.floor_z = e[0];
        } else {
            r.floor_z = auv_profile_z(p, f->spline, x_c);
        }
    }
    r.closest_x = c.s;
    r.theta_star = -atan(c.dz);
    return r;
}
