/*
 * auv_linearisation.h: the numerical linearisation of the vehicle at the trim and the propeller-moment
 * trim (x_0, beta_0) of the LQ law, in C: the twins of vehicle_jacobian and propeller_moment_trim of
 * auv_cosim/linearisation.py, operation for operation (the same Richardson central differences, steps
 * and order of operations over the vehicle's body_rates of auv_dynamics.c).
 */
#ifndef AUV_LINEARISATION_H
#define AUV_LINEARISATION_H

#include "auv_design.h"
#include "auv_dynamics.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

#define AUV_DIFFERENCE_STEP 1e-6 /* DIFFERENCE_STEP: relative step of the central differences */

/* vehicle_jacobian: d s'/d s (6 x 6, row-major) and d s'/d beta (6) of Eqs. (1)-(2) at `state` = (u, w,
 * q, x_c, z_c, theta_c), wing angle beta and propeller rate nu, by central differences at step and step / 2
 * with one Richardson step, the step scaled by max(1, |value|) per variable.  The vehicle must be valid
 * (auv_vehicle_validate). */
void auv_vehicle_jacobian(const AuvVehicle *vehicle, const double state[6], double beta, double nu, double step,
                          double jac_s[36], double jac_beta[6]);

/* propeller_moment_trim(vehicle, u0, nu): x_0 = (w_0, 0, w_0 / u0, 0, 0) and beta_0, the equilibrium with
 * k = 0 over a flat floor of the affine true linearisation x' = A x + B beta + b (b of
 * auv_propeller_moment_bias at nu).  The w and q rows of the true linearisation's A and B are those of
 * the vehicle's Jacobian at the trim; its k row (the altimeter's gradient) does not enter.  0, or 1 with
 * `why` set (an invalid vehicle or speed, as true_linear_model refuses them). */
int auv_propeller_moment_trim(const AuvVehicle *vehicle, double u0, double nu, double x_0[AUV_N], double *beta_0,
                              char *why);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_LINEARISATION_H */
