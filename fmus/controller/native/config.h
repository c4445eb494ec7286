/*
 * config.h of the native controller.fmu: its variables and its hidden state.
 *
 * The variables (names, value references, types, causalities, start values) are generated from the
 * Python library's schema, auv_cosim.parameters.SCHEMAS["controller"], and the pythonfmu
 * controller's inputs and outputs (orchestrator/native_build.py writes variables.h), so both builds
 * have the same interface by construction.  The hidden state below is what the FMU state holds
 * besides the variables: auv_cosim.controller.Controller.get_state, plus the design.
 */
#ifndef CONFIG_H
#define CONFIG_H

#include "variables.h"

#include "auv_estimator.h"

/* Bump when ModelHidden changes: a serialised state of another layout is refused. */
#define MODEL_STATE_VERSION 2

typedef enum { KIND_LQG_LTR = 0, KIND_FW_LQG = 1 } ControllerKind;

typedef struct {
    int designed; /* exitInitializationMode succeeded */
    int kind;     /* ControllerKind */
    int output_feedback;
    double beta_max; /* rad */
    double K[AUV_N]; /* beta = K x_hat (Eq. 20) */
    double beta_offset; /* rad, beta_0 - K x_0 of the propeller-moment trim (0: the paper's law) */
    /* SpeedLoop: nu = sat(nu_trim + k_p (u0 - u) + k_i int (u0 - u) dt, nu_max) */
    double u0, nu_trim, k_p, k_i, nu_max, integral;
    /* output feedback, LQG/LTR: the internal estimator */
    AuvEstimator estimator;
    /* FW-LQG (FwLqgController): weighted design and its runtime state */
    AuvFilter f1, f3;
    AuvModel augmented;
    AuvGains fw;
    double fw_x_hat[AUV_MAX_STATES], fw_x3[2], fw_u_bar, fw_innovation;
} ModelHidden;

typedef struct {
    LaWorkspace ws;
    AuvFilterCache estimator_filters;
    AuvFilterCache fw_filters;
} ModelScratch;

#endif /* CONFIG_H */
