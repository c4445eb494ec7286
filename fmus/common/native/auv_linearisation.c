/*
 * auv_linearisation.c: vehicle_jacobian and propeller_moment_trim of auv_cosim/linearisation.py (see
 * auv_linearisation.h).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "auv_linearisation.h"

/* VehicleDynamics.derivatives at the point p = (u, w, q, x_c, z_c, theta_c, beta), nu held. */
static void rates(const AuvDynamics *d, const double p[7], double nu, double out[6])
{
    AuvWingTerms wing = auv_wing_input_terms(&d->wing, p[6]);
    AuvPropellerTerms prop = auv_propeller_input_terms(&d->propeller, nu);
    auv_body_rates(d->k, p[0], p[1], p[2], p[5], &wing, &prop, out);
}

/* (f(point + h e_index) - f(point - h e_index)) / (2 h) */
static void central(const AuvDynamics *d, const double point[7], double nu, int index, double h, double out[6])
{
    double plus[7], minus[7], f_plus[6], f_minus[6];
    memcpy(plus, point, sizeof plus);
    memcpy(minus, point, sizeof minus);
    plus[index] += h;
    minus[index] -= h;
    rates(d, plus, nu, f_plus);
    rates(d, minus, nu, f_minus);
    for (int k = 0; k < 6; k++) out[k] = (f_plus[k] - f_minus[k]) / (2.0 * h);
}

/* _richardson_column: 2 D(h/2) - D(h) */
static void richardson_column(const AuvDynamics *d, const double point[7], double nu, int index, double step,
                              double out[6])
{
    double half[6], full[6];
    central(d, point, nu, index, 0.5 * step, half);
    central(d, point, nu, index, step, full);
    for (int k = 0; k < 6; k++) out[k] = 2.0 * half[k] - full[k];
}

void auv_vehicle_jacobian(const AuvVehicle *vehicle, const double state[6], double beta, double nu, double step,
                          double jac_s[36], double jac_beta[6])
{
    AuvDynamics d;
    auv_dynamics_init(vehicle, &d);
    double point[7] = {state[0], state[1], state[2], state[3], state[4], state[5], beta};
    for (int i = 0; i < 7; i++) {
        double column[6], size = fabs(point[i]);
        richardson_column(&d, point, nu, i, step * (size > 1.0 ? size : 1.0), column);
        for (int k = 0; k < 6; k++) {
            if (i < 6) jac_s[k * 6 + i] = column[k];
            else jac_beta[k] = column[k];
        }
    }
}

int auv_propeller_moment_trim(const AuvVehicle *vehicle, double u0, double nu, double x_0[AUV_N], double *beta_0,
                              char *why)
{
    /* true_linear_model's checks */
    if (!(isfinite(u0) && u0 > 0.0)) {
        snprintf(why, AUV_WHY, "u0=%.17g must be > 0 m/s", u0);
        return 1;
    }
    if (auv_vehicle_validate(vehicle, why, AUV_WHY)) return 1;
    /* the trim over the flat floor y_d = 10 m below: z_c = -10; the vehicle's rates do not depend on z_c */
    double state[6] = {u0, 0.0, 0.0, 0.0, -10.0, 0.0}, jac_s[36], jac_beta[6];
    auv_vehicle_jacobian(vehicle, state, 0.0, nu, AUV_DIFFERENCE_STEP, jac_s, jac_beta);
    enum { W = 1, Q = 2, THETA_C = 5 };
    /* A[0:2, 0] = jac_s[1:3, w], A[0:2, 2] = jac_s[1:3, theta_c], B[0:2] = jac_beta[1:3] */
    double a00 = jac_s[W * 6 + W], a02 = jac_s[W * 6 + THETA_C], a10 = jac_s[Q * 6 + W], a12 = jac_s[Q * 6 + THETA_C];
    double b0 = jac_beta[W], b1 = jac_beta[Q];
    double b[AUV_N];
    auv_propeller_moment_bias(vehicle, u0, nu, b);
    /* unknowns (w, beta); theta = w / u0 enters the w and q rows through A[:, 2] (the restoring term) */
    double rows[4] = {a00 + a02 / u0, b0, a10 + a12 / u0, b1};
    double rhs[2] = {-b[0], -b[1]};
    auv_solve2(rows, 1, rhs); /* numpy.linalg.solve */
    double w_0 = rhs[0];
    x_0[0] = w_0;
    x_0[1] = 0.0;
    x_0[2] = w_0 / u0;
    x_0[3] = 0.0;
    x_0[4] = 0.0;
    *beta_0 = rhs[1];
    return 0;
}
