/*
 * auv_estimator.h: the discrete-time estimators of x = (w, q, theta, k, x_f) (paper Eqs. 19, 23-28)
 * with the innovation gate: the C twin of auv_cosim/estimation.py's StateEstimator.  One
 * implementation for the controller's internal estimator (output feedback) and estimator.fmu.
 *
 * Modes: linear (sampled Kalman filter of Eqs. 15-16), paper_ekf (Eqs. 26-28, the fixed gain of the
 * linear design) and full_ekf (continuous-discrete EKF, covariance propagated with the Jacobian).
 * See estimation.py's module docstring for the scheme; this file follows it operation for operation.
 */
#ifndef AUV_ESTIMATOR_H
#define AUV_ESTIMATOR_H

#include <stdint.h>

#include "auv_design.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

typedef enum { AUV_LINEAR = 0, AUV_PAPER_EKF = 1, AUV_FULL_EKF = 2 } AuvEstimatorMode;

/* "linear", "paper_ekf", "full_ekf" -> mode; -1 for anything else. */
int auv_estimator_mode(const char *name);

/* GatingParams of estimation.py. */
typedef struct {
    double innovation_gate;
    int32_t max_consecutive_rejections;
} AuvGating;

int auv_gating_validate(const AuvGating *g, char *why);

typedef struct {
    /* from the design, fixed after initialisation */
    int mode;
    AuvModel model;                /* the controller's linear model (Eqs. 15-16) */
    double Q_o[AUV_N * AUV_N];     /* B B^T + G G^T */
    double R_o;
    double gate;
    int64_t max_consecutive_rejections;
    double constants[13];          /* NonlinearEstimatorModel.constants: A[:2,:2], (M_I^p)^-1, C_f, u0, A_f, b_w, b_q */
    int has_bias;                  /* the model's rates have the constant term b (propeller_moment_model = 1) */
    double bias[AUV_N];            /* b of propeller_moment_bias (zero without one) */
    AuvWingConstants wing;
    /* the estimate and the gate's bookkeeping */
    double x_hat[AUV_N];
    int has_P;                     /* full EKF: P set (after the first step) */
    double P[AUV_N * AUV_N];
    int has_p_missed;              /* fixed-gain modes: covariance after missed updates, for the gate */
    double p_missed[AUV_N * AUV_N];
    double innovation;             /* m, of the last valid sample */
    double normalised_innovation;  /* innovation / sqrt(S) */
    int64_t rejected_count, invalid_count, consecutive_rejections;
} AuvEstimator;

/* StateEstimator.__init__: `vehicle` is the controller's (hydro-scaled) vehicle, `model` its linear
 * model, (Q_o, R_o) the filter design's weights; `bias`: NULL (the paper's model) or the AUV_N entries of
 * the constant term b of x' = A x + B beta + b (auv_propeller_moment_bias): the linear mode adds
 * int_0^h e^{A s} ds b to its prediction, the EKFs b_w, b_q to their rates. */
int auv_estimator_init(AuvEstimator *e, const AuvVehicle *vehicle, const AuvModel *model, const double *Q_o,
                       double R_o, int mode, const AuvGating *gating, const double *bias, char *why);

/* StateEstimator.step: predict over h (s) with beta (rad) held, update with y (m) when valid.  0 on
 * success, else `why` set (a sampled filter that cannot be designed at this h).  `filters`: the
 * instance's cache of sampled filters (scratch space). */
int auv_estimator_step(AuvEstimator *e, double h, double beta, double y, int valid, AuvFilterCache *filters,
                       LaWorkspace *ws, char *why);

/* f_hat = C_f x_f_hat (rad/s). */
double auv_estimator_f_hat(const AuvEstimator *e);

int auv_estimator_valid(const AuvEstimator *e);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_ESTIMATOR_H */
