/*
 * design_probe.c: the native FMUs' design code (auv_design.c, auv_vehicle.c, linalg.c,
 * auv_linearisation.c) called from a test through ctypes, so that its gains, sampled filters and
 * propeller-moment trim can be compared with the Python library's (scipy) number for number.  The sequence of calls is model.c's exitInitializationMode.
 *
 * vehicle: the AuvVehicle fields in AUV_VEHICLE_FIELDS order (VehicleParams' field order);
 * design: u0, R_c, R_o, A_d, G_d, hydro_scale; weights: fw_k1, fw_a1, fw_b1, fw_k2, fw_a2, fw_b2.
 * Each function returns 0, or 1 with the refusal in `why` (AUV_WHY bytes).
 */
#include <string.h>

#include "auv_design.h"
#include "auv_linearisation.h"

#define EXPORT __attribute__((visibility("default")))

static AuvVehicle vehicle_of(const double *values)
{
    AuvVehicle p;
    memcpy(&p, values, sizeof p); /* a struct of doubles only */
    return p;
}

/* auv_lqg_ltr_design, as the native FMUs call it at exitInitializationMode */
static int design_of(const double *vehicle, const double *design, AuvModel *model, AuvGains *gains, LaWorkspace *ws,
                     char *why)
{
    AuvVehicle p = vehicle_of(vehicle), scaled;
    AuvDesignParams d = {design[0], design[1], design[2], design[3], design[4], design[5]};
    return auv_lqg_ltr_design(&p, &d, &scaled, model, gains, ws, why);
}

EXPORT int probe_vehicle_size(void) { return (int)(sizeof(AuvVehicle) / sizeof(double)); }

EXPORT int probe_lqg(const double *vehicle, const double *design, double *A, double *K, double *M, double *nu_trim,
                     char *why)
{
    static LaWorkspace ws; /* test code only: one call at a time */
    AuvModel model;
    AuvGains gains;
    if (design_of(vehicle, design, &model, &gains, &ws, why)) return 1;
    memcpy(A, model.A, AUV_N * AUV_N * sizeof(double));
    memcpy(K, gains.K, AUV_N * sizeof(double));
    memcpy(M, gains.M, AUV_N * sizeof(double));
    AuvVehicle p = vehicle_of(vehicle);
    return auv_trim_propeller_rate(&p, design[0], nu_trim, why, AUV_WHY);
}

EXPORT int probe_fw(const double *vehicle, const double *design, const double *weights, int *n, double *K,
                    double *M, char *why)
{
    static LaWorkspace ws;
    AuvModel model, augmented;
    AuvGains gains;
    AuvFilter f1, f3;
    AuvFrequencyWeights w = {weights[0], weights[1], weights[2], weights[3], weights[4], weights[5]};
    if (design_of(vehicle, design, &model, &gains, &ws, why) || auv_weight_filters(&w, &f1, &f3, why)) return 1;
    auv_augmented_model(&model, &f1, &f3, &augmented);
    if (auv_lqg_ltr_gains(&augmented, design[1], design[2], &gains, &ws, why)) return 1;
    *n = augmented.n;
    memcpy(K, gains.K, (size_t)augmented.n * sizeof(double));
    memcpy(M, gains.M, (size_t)augmented.n * sizeof(double));
    return 0;
}

EXPORT int probe_sampled(const double *vehicle, const double *design, double h, double *Phi, double *Gamma,
                         double *Q_d, double *L, double *P_prior, double *S, char *why)
{
    static LaWorkspace ws;
    static AuvSampledFilter f;
    AuvModel model;
    AuvGains gains;
    if (design_of(vehicle, design, &model, &gains, &ws, why) ||
        auv_sampled_filter(&model, gains.Q_o, design[2], NULL, NULL, h, &f, &ws, why))
        return 1;
    memcpy(Phi, f.Phi, AUV_N * AUV_N * sizeof(double));
    memcpy(Gamma, f.Gamma, AUV_N * sizeof(double));
    memcpy(Q_d, f.Q_d, AUV_N * AUV_N * sizeof(double));
    memcpy(L, f.L, AUV_N * sizeof(double));
    memcpy(P_prior, f.P_prior, AUV_N * AUV_N * sizeof(double));
    *S = f.S;
    return 0;
}

/* propeller_moment_bias and propeller_moment_trim of the model's (hydro-scaled) vehicle at the propeller rate
 * nu, as the native controller calls them; and vehicle_jacobian at the trim over the flat floor. */
EXPORT int probe_propeller_trim(const double *vehicle, double u0, double nu, double *bias, double *x_0,
                                double *beta_0, double *jac_s, double *jac_beta, char *why)
{
    AuvVehicle p = vehicle_of(vehicle);
    auv_propeller_moment_bias(&p, u0, nu, bias);
    if (auv_propeller_moment_trim(&p, u0, nu, x_0, beta_0, why)) return 1;
    double state[6] = {u0, 0.0, 0.0, 0.0, -10.0, 0.0};
    auv_vehicle_jacobian(&p, state, 0.0, nu, AUV_DIFFERENCE_STEP, jac_s, jac_beta);
    return 0;
}
