/*
 * config.h of the native estimator.fmu: its variables (the generated variables.h, from
 * auv_cosim.parameters.SCHEMAS["estimator"] and the pythonfmu estimator's inputs and outputs) and
 * its hidden state: auv_cosim.estimation.StateEstimator's (auv_estimator.h).
 */
#ifndef CONFIG_H
#define CONFIG_H

#include "variables.h"

#include "auv_estimator.h"

/* Bump when ModelHidden changes: a serialised state of another layout is refused. */
#define MODEL_STATE_VERSION 2

typedef struct {
    int designed; /* exitInitializationMode succeeded */
    AuvEstimator estimator;
} ModelHidden;

typedef struct {
    LaWorkspace ws;
    AuvFilterCache filters;
} ModelScratch;

#endif /* CONFIG_H */
