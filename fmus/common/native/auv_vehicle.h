/*
 * auv_vehicle.h: the vehicle's coefficients and force kernels (paper Eqs. 1-7, Appendix A) in C.
 *
 * The C twin of auv_cosim/vehicle.py, function for function and operation for operation in the same
 * order, so that the native FMUs give the Python library's numbers to rounding (the tests compare
 * them).  The Python library stays the reference; a change there must be made here too, and
 * tests/test_native_controller.py fails until it is.
 */
#ifndef AUV_VEHICLE_H
#define AUV_VEHICLE_H

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

/* The fields of VehicleParams (auv_cosim/vehicle.py), in its order: X(name). */
#define AUV_VEHICLE_FIELDS(X)                                                                                  \
    X(C_xu) X(C_zw) X(C_zq) X(C_mw) X(C_mq) X(m) X(I_yy) X(g) X(rho) X(x_g) X(z_g) X(x_b) X(z_b) X(volume)     \
    X(X_udot) X(X_wdot) X(X_qdot) X(Z_wdot) X(Z_qdot) X(M_qdot) X(C_zow) X(C_xow) X(d_aw) X(c_w) X(b_w)        \
    X(crossflow_coefficient) X(beta_max) X(C_t0) X(C_t1) X(C_t2) X(C_t3) X(C_q0) X(C_q1) X(C_q2) X(C_q3)      \
    X(C_n) X(D_p) X(d_ap) X(coriolis_sign) X(crossflow_abs) X(wing_moment_printed) X(propeller_pitch_moment)

#define AUV_DECLARE_FIELD(name) double name;
typedef struct {
    AUV_VEHICLE_FIELDS(AUV_DECLARE_FIELD)
} AuvVehicle;
#undef AUV_DECLARE_FIELD


/* VehicleParams._wing_constants (9) and _propeller_constants (12). */
typedef struct {
    double c_zow, c_xow, c_cross, cross_abs, induced, half_rho_s, arm_chord, d_aw, printed;
} AuvWingConstants;

/* _wing_input_terms: everything of Eq. (6) that depends on the parameters and beta only. */
typedef struct {
    double beta, sb, cb, c_zow, c_xow, c_cross, cross_abs, induced, half_rho_s, lever_z, lever_x, printed;
} AuvWingTerms;

typedef struct {
    double d, rho_d4, rho_d3_cn, rho_d5, t0, t1, t2, t3, q0, q1, q2, q3;
} AuvPropellerConstants;

typedef struct {
    double inv_nu_d, thrust, heave, torque, t0, t1, t2, t3, q0, q1, q2, q3;
} AuvPropellerTerms;

/* Force and moment (X [N], Z [N], M [N.m]). */
typedef struct {
    double x, z, m;
} AuvForce;

/* VehicleParams.validate: 0 if valid, else writes the reason (naming the parameter) into `why`. */
int auv_vehicle_validate(const AuvVehicle *p, char *why, unsigned long why_size);

/* with_scaled_hydrodynamics: the D_h coefficients C_xu, C_zw, C_zq, C_mw, C_mq times `scale`. */
AuvVehicle auv_vehicle_scaled(const AuvVehicle *p, double scale);

AuvWingConstants auv_wing_constants(const AuvVehicle *p);
AuvWingTerms auv_wing_input_terms(const AuvWingConstants *c, double beta);
/* Eq. (6): wing force at body speeds (u, w) (m/s). */
AuvForce auv_wing_kernel(const AuvWingTerms *t, double u, double w);

/* _wing_kernel_dw: d/dw of (Z_w, M_w) at (u, w), analytically (the EKF's Jacobian). */
void auv_wing_kernel_dw(const AuvWingTerms *t, double u, double w, double *d_z, double *d_m);

AuvPropellerConstants auv_propeller_constants(const AuvVehicle *p);
AuvPropellerTerms auv_propeller_input_terms(const AuvPropellerConstants *c, double nu);
/* Eq. (7): propeller force at (u, w) (m/s). */
AuvForce auv_propeller_kernel(const AuvPropellerTerms *t, double u, double w);

/* Net surge force (N) at (u0, w = 0, q = 0, beta = 0, theta = 0) for propeller rate nu (rev/s). */
double auv_surge_force_at_trim(const AuvVehicle *p, double u0, double nu);

/* trim_propeller_rate: nu0 (rev/s) balancing surge at u0 (m/s), Brent's method to full precision.
 * 0 on success; else writes the reason into `why`. */
int auv_trim_propeller_rate(const AuvVehicle *p, double u0, double *nu0, char *why, unsigned long why_size);

/* saturate: clip value to [-limit, limit] (Python's max(-limit, min(limit, value))). */
double auv_saturate(double value, double limit);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_VEHICLE_H */
