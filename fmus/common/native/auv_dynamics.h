/*
 * auv_dynamics.h: the nonlinear vehicle of auv_cosim/vehicle.py (Eqs. 1-2) integrated in C.
 *
 * body_rates, _rk4 and _integrate (RK4 on the fixed internal step, whole steps and one shorter last
 * step for the remainder, inputs held) and VehicleDynamics' constants (the drag entries, the rigid
 * body, the restoring constants and M_I^-1), operation for operation as the Python kernels, over the
 * wing and propeller kernels of auv_vehicle.c.
 *
 * M_I^-1: numpy.linalg.inv (LAPACK dgesv of OpenBLAS) is reproduced by a left-looking LU with
 * partial pivoting and reciprocal scaling, then the triangular solves column by column; for the
 * paper's M_I (diagonal: x_g = z_g = 0, no coupled added masses) that is exact, for a general M_I
 * it agrees with numpy's to an ulp.
 */
#ifndef AUV_DYNAMICS_H
#define AUV_DYNAMICS_H

#include "auv_vehicle.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

#define AUV_DYNAMICS_CONSTANTS 21

/* VehicleDynamics: constants k of body_rates, _wing_constants, _propeller_constants. */
typedef struct {
    double k[AUV_DYNAMICS_CONSTANTS];
    AuvWingConstants wing;
    AuvPropellerConstants propeller;
} AuvDynamics;

void auv_dynamics_init(const AuvVehicle *p, AuvDynamics *d);
int auv_dynamics_valid(const AuvDynamics *d);

/* body_rates: d/dt of (u, w, q, x_c, z_c, theta_c) */
void auv_body_rates(const double k[AUV_DYNAMICS_CONSTANTS], double u, double w, double q, double th,
                    const AuvWingTerms *wing, const AuvPropellerTerms *prop, double out[6]);

/* _integrate: the state s (6) over h with beta and nu held, internal steps of dt.  0, or 1 when h / dt
 * is beyond any count of steps (then s is unchanged). */
int auv_integrate(const AuvDynamics *d, double s[6], double beta, double nu, double h, double dt);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_DYNAMICS_H */
