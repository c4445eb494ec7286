/*
 * auv_dynamics.c: body_rates, _rk4, _integrate and VehicleDynamics' constants (auv_dynamics.h).
 */
#include <math.h>

#include "auv_dynamics.h"

/* numpy.linalg.inv of the 3x3 M_I (see auv_dynamics.h): a[i][j], row major. */
static void inverse3(const double m[3][3], double inv[3][3])
{
    double a[3][3];
    int piv[3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) a[i][j] = m[i][j];
    /* left-looking LU (OpenBLAS getf2): column j gets the earlier interchanges, its U part by dot
     * products, its L part by a matrix-vector update, the pivot search, the row swap of the columns so
     * far, the scaling by the pivot's reciprocal */
    for (int j = 0; j < 3; j++) {
        for (int i = 0; i < j; i++) {
            int ip = piv[i];
            if (ip != i) {
                double t = a[i][j];
                a[i][j] = a[ip][j];
                a[ip][j] = t;
            }
        }
        for (int i = 1; i < j; i++) {
            double dot = 0.0;
            for (int k = 0; k < i; k++) dot += a[i][k] * a[k][j];
            a[i][j] -= dot;
        }
        for (int i = j; i < 3; i++) {
            double acc = 0.0;
            for (int k = 0; k < j; k++) acc += a[i][k] * a[k][j];
            a[i][j] -= acc;
        }
        int jp = j;
        for (int i = j + 1; i < 3; i++)
            if (fabs(a[i][j]) > fabs(a[jp][j])) jp = i;
        piv[j] = jp;
        double r = 1.0 / a[jp][j];
        if (jp != j)
            for (int k = 0; k <= j; k++) {
                double t = a[j][k];
                a[j][k] = a[jp][k];
                a[jp][k] = t;
            }
        for (int i = j + 1; i < 3; i++) a[i][j] *= r;
    }
    /* getrs: the interchanges on the identity, then L (unit) and U column by column */
    double b[3][3] = {{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}};
    for (int i = 0; i < 3; i++) {
        int ip = piv[i];
        if (ip != i)
            for (int c = 0; c < 3; c++) {
                double t = b[i][c];
                b[i][c] = b[ip][c];
                b[ip][c] = t;
            }
    }
    for (int c = 0; c < 3; c++) {
        for (int k = 0; k < 3; k++)
            for (int i = k + 1; i < 3; i++) b[i][c] -= a[i][k] * b[k][c];
        for (int k = 2; k >= 0; k--) {
            b[k][c] = b[k][c] * (1.0 / a[k][k]);
            for (int i = 0; i < k; i++) b[i][c] -= a[i][k] * b[k][c];
        }
    }
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) inv[i][j] = b[i][j];
}

void auv_dynamics_init(const AuvVehicle *p, AuvDynamics *d)
{
    double m = p->m;
    /* inertia_matrix (Eq. 1, Appendix A Mi) */
    const double mi[3][3] = {{m - p->X_udot, -p->X_wdot, m * p->z_g - p->X_qdot},
                             {-p->X_wdot, m - p->Z_wdot, -m * p->x_g - p->Z_qdot},
                             {m * p->z_g - p->X_qdot, -m * p->x_g - p->Z_qdot, p->I_yy - p->M_qdot}};
    double inv[3][3];
    inverse3(mi, inv);
    /* _restoring_constants: (W - B, z_g W - z_b B, x_g W - x_b B) */
    double weight = p->m * p->g, buoyancy = p->rho * p->g * p->volume;
    double k[AUV_DYNAMICS_CONSTANTS] = {p->C_xu, p->C_zw, p->C_zq, p->C_mw, p->C_mq, p->m, p->x_g, p->z_g,
                                        p->coriolis_sign * p->m, weight - buoyancy,
                                        p->z_g * weight - p->z_b * buoyancy, p->x_g * weight - p->x_b * buoyancy,
                                        inv[0][0], inv[0][1], inv[0][2], inv[1][0], inv[1][1], inv[1][2],
                                        inv[2][0], inv[2][1], inv[2][2]};
    for (int i = 0; i < AUV_DYNAMICS_CONSTANTS; i++) d->k[i] = k[i];
    d->wing = auv_wing_constants(p);
    d->propeller = auv_propeller_constants(p);
}

int auv_dynamics_valid(const AuvDynamics *d)
{
    for (int i = 0; i < AUV_DYNAMICS_CONSTANTS; i++)
        if (!isfinite(d->k[i])) return 0;
    const double *w = &d->wing.c_zow, *pr = &d->propeller.d;
    for (int i = 0; i < 9; i++)
        if (!isfinite(w[i])) return 0;
    for (int i = 0; i < 12; i++)
        if (!isfinite(pr[i])) return 0;
    return 1;
}

void auv_body_rates(const double k[AUV_DYNAMICS_CONSTANTS], double u, double w, double q, double th,
                    const AuvWingTerms *wing, const AuvPropellerTerms *prop, double out[6])
{
    AuvForce fw = auv_wing_kernel(wing, u, w);
    AuvForce fp = auv_propeller_kernel(prop, u, w);
    double c_xu = k[0], c_zw = k[1], c_zq = k[2], c_mw = k[3], c_mq = k[4], m = k[5], x_g = k[6], z_g = k[7];
    double sm = k[8], net = k[9], moment_z = k[10], moment_x = k[11];
    double st = sin(th), ct = cos(th);
    double mq = m * q;
    double fx = -sm * q * w + mq * x_g * q + u * c_xu * u + fw.x + fp.x - net * st;
    double fz = sm * q * u + mq * z_g * q + u * (c_zw * w + c_zq * q) + fw.z + fp.z + net * ct;
    double fm = -mq * (x_g * u + z_g * w) + u * (c_mw * w + c_mq * q) + fw.m + fp.m - moment_z * st - moment_x * ct;
    out[0] = k[12] * fx + k[13] * fz + k[14] * fm;
    out[1] = k[15] * fx + k[16] * fz + k[17] * fm;
    out[2] = k[18] * fx + k[19] * fz + k[20] * fm;
    out[3] = u * ct + w * st;
    out[4] = -u * st + w * ct;
    out[5] = q;
}

/* _rk4 */
static void rk4(const double k[AUV_DYNAMICS_CONSTANTS], double s[6], const AuvWingTerms *wing,
                const AuvPropellerTerms *prop, double dt)
{
    double u = s[0], w = s[1], q = s[2], x = s[3], z = s[4], th = s[5];
    double h2 = 0.5 * dt;
    double r1[6], r2[6], r3[6], r4[6];
    auv_body_rates(k, u, w, q, th, wing, prop, r1);
    auv_body_rates(k, u + h2 * r1[0], w + h2 * r1[1], q + h2 * r1[2], th + h2 * r1[5], wing, prop, r2);
    auv_body_rates(k, u + h2 * r2[0], w + h2 * r2[1], q + h2 * r2[2], th + h2 * r2[5], wing, prop, r3);
    auv_body_rates(k, u + dt * r3[0], w + dt * r3[1], q + dt * r3[2], th + dt * r3[5], wing, prop, r4);
    double h6 = dt / 6.0;
    s[0] = u + h6 * (r1[0] + 2.0 * (r2[0] + r3[0]) + r4[0]);
    s[1] = w + h6 * (r1[1] + 2.0 * (r2[1] + r3[1]) + r4[1]);
    s[2] = q + h6 * (r1[2] + 2.0 * (r2[2] + r3[2]) + r4[2]);
    s[3] = x + h6 * (r1[3] + 2.0 * (r2[3] + r3[3]) + r4[3]);
    s[4] = z + h6 * (r1[4] + 2.0 * (r2[4] + r3[4]) + r4[4]);
    s[5] = th + h6 * (r1[5] + 2.0 * (r2[5] + r3[5]) + r4[5]);
}

int auv_integrate(const AuvDynamics *d, double s[6], double beta, double nu, double h, double dt)
{
    AuvWingTerms wing = auv_wing_input_terms(&d->wing, beta);
    AuvPropellerTerms prop = auv_propeller_input_terms(&d->propeller, nu);
    double steps = h / dt + 1e-9;
    if (!(steps < 9.0e15)) return 1; /* int(h / dt + 1e-9) would not be an exact count */
    long long n = (long long)steps;  /* int(): toward zero */
    for (long long i = 0; i < n; i++) rk4(d->k, s, &wing, &prop, dt);
    double rest = h - (double)n * dt;
    if (rest > 1e-12 * (1.0 > h ? 1.0 : h)) rk4(d->k, s, &wing, &prop, rest);
    return 0;
}
