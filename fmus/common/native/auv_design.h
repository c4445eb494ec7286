/*
 * auv_design.h: the linearised model (Eqs. 10, 14-16), the LQG/LTR gains (Eqs. 17-24), the
 * frequency-weighted LQG model (Sec. 5.3, Appendix B) and the sampled Kalman filter at a
 * communication step h, in C: the twins of auv_cosim/linear_model.py, lqg.py, fwlqg.py and the
 * sampled_filter of estimation.py.
 *
 * Matrices are row-major, packed n x n (a[i * n + j]).  Nothing allocates: the caller owns every
 * struct and the linalg workspace.
 */
#ifndef AUV_DESIGN_H
#define AUV_DESIGN_H

#include "auv_vehicle.h"
#include "linalg.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

#define AUV_N 5          /* x = (w, q, theta, k, x_f) */
#define AUV_MAX_STATES 8 /* FW-LQG: x3 (F3, <= 2 states), x (5), x1 (F1, <= 1 state) */
#define AUV_WHY 256      /* capacity of a refusal message */

/* A single-input single-output state-space model x' = A x + B u + G xi, y = C x. */
typedef struct {
    int n;
    double A[AUV_MAX_STATES * AUV_MAX_STATES];
    double B[AUV_MAX_STATES];
    double G[AUV_MAX_STATES];
    double C[AUV_MAX_STATES];
    double u0; /* m/s, speed of the linearisation */
} AuvModel;

/* DesignParams of auv_cosim/lqg.py (the figure captions' values). */
typedef struct {
    double u0, R_c, R_o, A_d, G_d, hydro_scale;
} AuvDesignParams;

/* FrequencyWeights: F(s) = k (1 + s/a) / (1 + s/b) for F1 (output) and F2 (wing angle). */
typedef struct {
    double fw_k1, fw_a1, fw_b1, fw_k2, fw_a2, fw_b2;
} AuvFrequencyWeights;

/* A SISO filter (A, B, C, D) with at most 2 states. */
typedef struct {
    int n;
    double A[4], B[2], C[2], D;
} AuvFilter;

typedef struct {
    int n;
    double K[AUV_MAX_STATES]; /* beta = K x_hat, K = -R_c^-1 B^T P (Eq. 22) */
    double M[AUV_MAX_STATES]; /* M = S C^T R_o^-1 (Eq. 24) */
    double Q_o[AUV_MAX_STATES * AUV_MAX_STATES]; /* B B^T + G G^T */
    double R_o;
} AuvGains;

/* SampledFilter of estimation.py at step h, plus the series filter F3's ZOH matrices for FW-LQG. */
typedef struct {
    double h;
    int n;
    double Phi[AUV_MAX_STATES * AUV_MAX_STATES];
    double Gamma[AUV_MAX_STATES];
    double Gamma_b[AUV_MAX_STATES]; /* int_0^h e^{A s} ds b of the model's bias b (zero without one) */
    double Q_d[AUV_MAX_STATES * AUV_MAX_STATES];
    double R_d;
    double L[AUV_MAX_STATES];
    double P_prior[AUV_MAX_STATES * AUV_MAX_STATES];
    double S;
    int n3;
    double Phi3[4], Gamma3[2];
} AuvSampledFilter;

/* The sampled filters of the last few distinct steps (least recently used replaced), so that a host
 * with a fixed step designs once and one with a step that changes at every call pays one bounded
 * design per call and no memory.  The cache remembers the design it was made for (model, Q_o, R_o,
 * F3) and empties itself when asked for another one, so it is derived data only: it lives in an
 * instance's scratch space, not in its FMU state, and a restored state finds it or rebuilds it. */
#define AUV_FILTER_CACHE 4
typedef struct {
    AuvSampledFilter entry[AUV_FILTER_CACHE];
    unsigned long long last_used[AUV_FILTER_CACHE];
    unsigned long long clock;
    int count;
    int keyed;
    AuvModel key_model;
    double key_Q_o[AUV_MAX_STATES * AUV_MAX_STATES];
    double key_R_o;
    AuvFilter key_f3;
    int key_has_bias;
    double key_bias[AUV_MAX_STATES];
} AuvFilterCache;

int auv_design_validate(const AuvDesignParams *d, char *why);
int auv_weights_validate(const AuvFrequencyWeights *w, char *why);

/* linear_model of the (already hydro-scaled) vehicle at u0 with disturbance model (A_d, G_d). */
int auv_linear_model(const AuvVehicle *p, double u0, double A_d, double G_d, AuvModel *out, char *why);

/* x = M^-1 b for a 2 x 2 M, `columns` right-hand sides (row-major 2 x columns, overwritten), by LU with
 * partial pivoting as LAPACK's dgesv (numpy.linalg.solve). */
void auv_solve2(const double M[4], int columns, double *b);

/* (M_I^p)^-1, the inverse of the (w, q) block of the inertia matrix, row-major 2 x 2. */
void auv_heave_pitch_inertia_inverse(const AuvVehicle *p, double out[4]);

/* lqg_ltr_gains: Q_c = C^T C, R_c; Q_o = B B^T + G G^T, R_o; refuses (returns nonzero, `why` set) a
 * design without a stabilising solution. */
int auv_lqg_ltr_gains(const AuvModel *model, double R_c, double R_o, AuvGains *out, LaWorkspace *ws, char *why);

/* lqg_ltr_design: validate the vehicle and the design, the linear model of the vehicle with its
 * hydrodynamics scaled by hydro_scale (into *model_vehicle and *model) and its LQG/LTR gains. */
int auv_lqg_ltr_design(const AuvVehicle *vehicle, const AuvDesignParams *design, AuvVehicle *model_vehicle,
                       AuvModel *model, AuvGains *gains, LaWorkspace *ws, char *why);

/* weight_filters: F1 and F3 = F2^-1 F1 (series realisation as control.series). */
int auv_weight_filters(const AuvFrequencyWeights *w, AuvFilter *f1, AuvFilter *f3, char *why);

/* augmented_model: x_bar = (x3, x, x1). */
void auv_augmented_model(const AuvModel *model, const AuvFilter *f1, const AuvFilter *f3, AuvModel *out);

/* propeller_moment_bias of linear_model.py: b (AUV_N) = (M_I^p)^-1 (Z_p0, M_p0) in the w and q rows, the
 * propeller's force at (u0, w = 0) and rate nu (rev/s; the surge trim for the library's default), zero
 * elsewhere (and all zero when the vehicle's propeller_pitch_moment is 0). */
void auv_propeller_moment_bias(const AuvVehicle *p, double u0, double nu, double b[AUV_N]);

/* EstimatorModelParams.validate: 0 for propeller_moment_model 0 or 1, else 1 with the reason in why. */
int auv_check_propeller_moment_model(int propeller_moment_model, char *why);

/* The estimator model's propeller bias of an FMU's parameters (make_estimator, Controller): 0 if
 * propeller_moment_model is 0 (b untouched, *use = 0), else b = auv_propeller_moment_bias of the unscaled
 * vehicle p at the surge trim of u0 and *use = 1; 1 with the reason in why for a value other than 0 or 1
 * (EstimatorModelParams.validate) or a trim that cannot be found. */
int auv_estimator_model_bias(const AuvVehicle *p, double u0, int propeller_moment_model, double b[AUV_N], int *use,
                             char *why);

/* sampled_filter at step h (s): Van Loan Phi and Q_d, ZOH Gamma, R_d = R_o / h, the DARE's P_prior,
 * S and the current-estimator gain L; for f3 != NULL, e^{A3 h} and its ZOH input vector; for bias != NULL
 * (model->n entries), Gamma_b = int_0^h e^{A s} ds bias (StateEstimator._bias_step). */
int auv_sampled_filter(const AuvModel *model, const double *Q_o, double R_o, const AuvFilter *f3,
                       const double *bias, double h, AuvSampledFilter *out, LaWorkspace *ws, char *why);

void auv_filter_cache_clear(AuvFilterCache *cache);

/* The cached filter for step h, designed on a miss.  NULL on a refusal (`why` set). */
const AuvSampledFilter *auv_filter_for(AuvFilterCache *cache, const AuvModel *model, const double *Q_o, double R_o,
                                       const AuvFilter *f3, const double *bias, double h, LaWorkspace *ws,
                                       char *why);

/* Plausibility of a model read from serialised bytes (dimension in range, finite entries). */
int auv_model_valid(const AuvModel *model);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_DESIGN_H */
