/*
 * auv_vehicle.c: Eqs. (6)-(7) and the surge trim in C, operation for operation as auv_cosim/vehicle.py
 * (see auv_vehicle.h).
 */
#include <math.h>
#include <stdio.h>

#include "auv_vehicle.h"

#define PI 3.14159265358979323846

static int refuse(char *why, unsigned long why_size, const char *name, double value, const char *rule)
{
    snprintf(why, why_size, "vehicle parameter %s=%.17g must be %s", name, value, rule);
    return 1;
}

int auv_vehicle_validate(const AuvVehicle *p, char *why, unsigned long why_size)
{
#define POSITIVE(name) \
    if (!(isfinite(p->name) && p->name > 0.0)) return refuse(why, why_size, #name, p->name, "> 0");
    POSITIVE(m) POSITIVE(I_yy) POSITIVE(rho) POSITIVE(c_w) POSITIVE(b_w) POSITIVE(D_p) POSITIVE(beta_max)
    POSITIVE(volume)
#undef POSITIVE
#define FINITE(name) \
    if (!isfinite(p->name)) return refuse(why, why_size, #name, p->name, "finite");
    AUV_VEHICLE_FIELDS(FINITE)
#undef FINITE
    if (p->coriolis_sign != 1.0 && p->coriolis_sign != -1.0)
        return refuse(why, why_size, "coriolis_sign", p->coriolis_sign, "+1 or -1");
#define SWITCH(name) \
    if (p->name != 0.0 && p->name != 1.0) return refuse(why, why_size, #name, p->name, "0 or 1");
    SWITCH(crossflow_abs) SWITCH(wing_moment_printed) SWITCH(propeller_pitch_moment)
#undef SWITCH
    /* inertia_matrix (Eq. 1, Appendix A Mi) must be invertible */
    double m = p->m;
    double a00 = m - p->X_udot, a01 = -p->X_wdot, a02 = m * p->z_g - p->X_qdot;
    double a11 = m - p->Z_wdot, a12 = -m * p->x_g - p->Z_qdot, a22 = p->I_yy - p->M_qdot;
    double det = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02);
    if (fabs(det) < 1e-12) {
        snprintf(why, why_size, "vehicle inertia matrix M_I is singular (check m, I_yy and added masses)");
        return 1;
    }
    return 0;
}

AuvVehicle auv_vehicle_scaled(const AuvVehicle *p, double scale)
{
    AuvVehicle s = *p;
    s.C_xu = p->C_xu * scale;
    s.C_zw = p->C_zw * scale;
    s.C_zq = p->C_zq * scale;
    s.C_mw = p->C_mw * scale;
    s.C_mq = p->C_mq * scale;
    return s;
}

AuvWingConstants auv_wing_constants(const AuvVehicle *p)
{
    double s_w = p->b_w * p->c_w;
    AuvWingConstants c = {p->C_zow,
                          p->C_xow,
                          p->crossflow_coefficient,
                          p->crossflow_abs != 0.0 ? 1.0 : 0.0,
                          p->c_w / (2.0 * PI * p->b_w),
                          0.5 * p->rho * s_w,
                          0.2 * p->c_w,
                          p->d_aw,
                          p->wing_moment_printed != 0.0 ? 1.0 : 0.0};
    return c;
}

AuvWingTerms auv_wing_input_terms(const AuvWingConstants *c, double beta)
{
    double sb = sin(beta), cb = cos(beta);
    AuvWingTerms t = {beta,         sb,      cb,          c->c_zow,
                      c->c_xow,     c->c_cross, c->cross_abs, c->induced,
                      c->half_rho_s, c->d_aw - c->arm_chord * cb, c->arm_chord * sb, c->printed};
    return t;
}

AuvForce auv_wing_kernel(const AuvWingTerms *t, double u, double w)
{
    AuvForce f = {0.0, 0.0, 0.0};
    double v2 = u * u + w * w;
    if (v2 == 0.0) return f;
    double alpha = asin(w / sqrt(v2)) + t->beta;          /* Eq. (4): epsilon + beta */
    double lift = t->c_zow * alpha;
    double cross = t->cross_abs != 0.0 ? fabs(alpha) * alpha : alpha * alpha;
    double c_zsw = -(lift + t->c_cross * cross);
    double c_xsw = -(t->c_xow + t->induced * lift * lift);
    double dyn = t->half_rho_s * v2;
    f.x = dyn * (c_zsw * t->sb + c_xsw * t->cb);
    f.z = dyn * (c_zsw * t->cb - c_xsw * t->sb);
    f.m = -f.z * t->lever_z + f.x * t->lever_x;
    if (t->printed != 0.0) f.m *= dyn;
    return f;
}

void auv_wing_kernel_dw(const AuvWingTerms *t, double u, double w, double *d_z, double *d_m)
{
    double v2 = u * u + w * w;
    *d_z = *d_m = 0.0;
    if (v2 == 0.0) return;
    double alpha = asin(w / sqrt(v2)) + t->beta;
    double d_alpha = fabs(u) / v2; /* d/dw asin(w / V) */
    double lift = t->c_zow * alpha;
    double d_lift = t->c_zow * d_alpha;
    double cross, d_cross;
    if (t->cross_abs != 0.0) {
        cross = fabs(alpha) * alpha;
        d_cross = 2.0 * fabs(alpha) * d_alpha;
    } else {
        cross = alpha * alpha;
        d_cross = 2.0 * alpha * d_alpha;
    }
    double c_zsw = -(lift + t->c_cross * cross);
    double d_c_zsw = -(d_lift + t->c_cross * d_cross);
    double c_xsw = -(t->c_xow + t->induced * lift * lift);
    double d_c_xsw = -(2.0 * t->induced * lift * d_lift);
    double dyn = t->half_rho_s * v2;
    double d_dyn = 2.0 * t->half_rho_s * w;
    double x_w = dyn * (c_zsw * t->sb + c_xsw * t->cb);
    double z_w = dyn * (c_zsw * t->cb - c_xsw * t->sb);
    double d_x_w = d_dyn * (c_zsw * t->sb + c_xsw * t->cb) + dyn * (d_c_zsw * t->sb + d_c_xsw * t->cb);
    double d_z_w = d_dyn * (c_zsw * t->cb - c_xsw * t->sb) + dyn * (d_c_zsw * t->cb - d_c_xsw * t->sb);
    double d_m_w = -d_z_w * t->lever_z + d_x_w * t->lever_x;
    if (t->printed != 0.0) {
        double m_w = -z_w * t->lever_z + x_w * t->lever_x;
        d_m_w = d_m_w * dyn + m_w * d_dyn;
    }
    *d_z = d_z_w;
    *d_m = d_m_w;
}

AuvPropellerConstants auv_propeller_constants(const AuvVehicle *p)
{
    double d = p->D_p, rho = p->rho;
    AuvPropellerConstants c = {d,       rho * pow(d, 4.0), rho * pow(d, 3.0) * p->C_n,
                               p->propeller_pitch_moment != 0.0 ? rho * pow(d, 5.0) : 0.0,
                               p->C_t0, p->C_t1, p->C_t2, p->C_t3, p->C_q0, p->C_q1, p->C_q2, p->C_q3};
    return c;
}

AuvPropellerTerms auv_propeller_input_terms(const AuvPropellerConstants *c, double nu)
{
    /* the propeller at rest gives no force (J_p is undefined there) */
    if (nu == 0.0) {
        AuvPropellerTerms rest = {0.0, 0.0, 0.0, 0.0, c->t0, c->t1, c->t2, c->t3, c->q0, c->q1, c->q2, c->q3};
        return rest;
    }
    double abs_nu = fabs(nu);
    AuvPropellerTerms t = {1.0 / (abs_nu * c->d), c->rho_d4 * abs_nu * nu, c->rho_d3_cn * abs_nu,
                           c->rho_d5 * abs_nu * nu, c->t0, c->t1, c->t2, c->t3, c->q0, c->q1, c->q2, c->q3};
    return t;
}

AuvForce auv_propeller_kernel(const AuvPropellerTerms *t, double u, double w)
{
    AuvForce f = {0.0, 0.0, 0.0};
    if (t->thrust == 0.0 && t->heave == 0.0) return f;
    double j = u * t->inv_nu_d; /* Eq. (5) */
    f.x = t->thrust * (t->t0 + j * (t->t1 + j * (t->t2 + j * t->t3)));
    f.m = t->torque != 0.0 ? -t->torque * (t->q0 + j * (t->q1 + j * (t->q2 + j * t->q3))) : 0.0;
    f.z = -t->heave * w;
    return f;
}

double auv_surge_force_at_trim(const AuvVehicle *p, double u0, double nu)
{
    AuvWingConstants wc = auv_wing_constants(p);
    AuvWingTerms wt = auv_wing_input_terms(&wc, 0.0);
    AuvForce wing = auv_wing_kernel(&wt, u0, 0.0);
    AuvPropellerConstants pc = auv_propeller_constants(p);
    AuvPropellerTerms pt = auv_propeller_input_terms(&pc, nu);
    AuvForce propeller = auv_propeller_kernel(&pt, u0, 0.0);
    double net = p->m * p->g - p->rho * p->g * p->volume; /* W - B of restoring_force */
    double gx = -net * sin(0.0);
    return p->C_xu * u0 * u0 + wing.x + propeller.x + gx;
}

/* Brent's method (Brent 1973, "Algorithms for Minimization without Derivatives", ch. 4): inverse
 * quadratic interpolation and secant steps safeguarded by bisection, on a bracket [a, b] with f(a) < 0
 * < f(b).  Stops when the bracket is down to a few ulps, so the result is the root to full precision
 * (the Python reference asks scipy's brentq for the same, xtol = 1e-14). */
static double brent_root(const AuvVehicle *p, double u0, double a, double b, double fa, double fb)
{
    double c = a, fc = fa, d = b - a, e = d;
    for (int iteration = 0; iteration < 200; iteration++) {
        if ((fb > 0.0) == (fc > 0.0)) {
            c = a;
            fc = fa;
            d = e = b - a;
        }
        if (fabs(fc) < fabs(fb)) {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        double tol = 2.0 * 2.220446049250313e-16 * fabs(b) + 0.5e-14;
        double half = 0.5 * (c - b);
        if (fabs(half) <= tol || fb == 0.0) return b;
        if (fabs(e) >= tol && fabs(fa) > fabs(fb)) {
            double s = fb / fa, pp, q;
            if (a == c) {
                pp = 2.0 * half * s;
                q = 1.0 - s;
            } else {
                double r = fb / fc;
                q = fa / fc;
                pp = s * (2.0 * half * q * (q - r) - (b - a) * (r - 1.0));
                q = (q - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if (pp > 0.0) q = -q;
            else pp = -pp;
            if (2.0 * pp < fmin(3.0 * half * q - fabs(tol * q), fabs(e * q))) {
                e = d;
                d = pp / q;
            } else {
                d = half;
                e = d;
            }
        } else {
            d = half;
            e = d;
        }
        a = b;
        fa = fb;
        b += fabs(d) > tol ? d : (half > 0.0 ? tol : -tol);
        fb = auv_surge_force_at_trim(p, u0, b);
    }
    return b;
}

int auv_trim_propeller_rate(const AuvVehicle *p, double u0, double *nu0, char *why, unsigned long why_size)
{
    if (!(isfinite(u0) && u0 > 0.0)) {
        snprintf(why, why_size, "u0=%.17g must be > 0 m/s", u0);
        return 1;
    }
    /* The K_T polynomial is a fit over J <= ~1.3; below that rate its cubic term extrapolates to
     * spurious thrust, so the search starts at J = 1.25 (as trim_propeller_rate does). */
    double lo = u0 / (1.25 * p->D_p);
    double f_lo = auv_surge_force_at_trim(p, u0, lo);
    if (!(f_lo < 0.0)) {
        snprintf(why, why_size, "no propeller rate in the K_T fit range balances surge at u0=%.17g m/s", u0);
        return 1;
    }
    double hi = 2.0 * lo;
    double f_hi = auv_surge_force_at_trim(p, u0, hi);
    while (f_hi < 0.0) {
        hi *= 2.0;
        if (hi > 1e4) {
            snprintf(why, why_size, "no propeller rate balances surge drag at u0=%.17g m/s", u0);
            return 1;
        }
        f_hi = auv_surge_force_at_trim(p, u0, hi);
    }
    if (!isfinite(f_hi)) {
        snprintf(why, why_size, "no propeller rate balances surge drag at u0=%.17g m/s", u0);
        return 1;
    }
    *nu0 = brent_root(p, u0, lo, hi, f_lo, f_hi);
    return 0;
}

double auv_saturate(double value, double limit)
{
    double clipped = value < limit ? value : limit; /* min(limit, value) */
    return clipped > -limit ? clipped : -limit;     /* max(-limit, ...) */
}
