/*
 * config.h of the toy FMU (tests/native_toy): a first-order low-pass y' = (u - y)/tau, written by hand
 * the way a real FMU's generated variables.h looks.  It exists to test the shared FMI layer
 * (fmus/common/native) and nothing else.
 */
#ifndef TOY_CONFIG_H
#define TOY_CONFIG_H

#include <stdint.h>

#define MODEL_IDENTIFIER "toy"
#define INSTANTIATION_TOKEN "{a2fd2dcc-088f-401b-87e5-af577c4bea1d}"
#define STRING_CAPACITY 64  /* bytes per String variable, the terminating NUL included */
#define MODEL_STATE_VERSION 1u /* layout of ModelData in a serialised FMU state */
#define MODEL_STATUS_VARIABLE fmi_status /* model_error sets it to 3, model_clear_status to 0 */

/* One field per FMI variable, named after it. */
typedef struct {
    int32_t fmi_status;           /* status of the last call: 0 OK, 3 Error (model_common.c keeps it) */
    double tau;                   /* s, time constant, > 0 */
    double gain;                  /* y_gain = gain * y */
    int32_t n;                    /* a logEvents message every n steps (0: none) */
    char label[STRING_CAPACITY];  /* put in front of those messages */
    double u;                     /* input */
    double y;                     /* output: the filter state */
    double y_gain;                /* output: gain * y */
} ModelVariables;

/* The part of the FMU state that is no variable. */
typedef struct {
    double x;      /* the filter state */
    int64_t steps; /* communication steps done since the start */
} ModelHidden;

/* Work space, not part of the FMU state: the decay factor of the last step, cached. */
typedef struct {
    double h, tau, a; /* a = 1 - exp(-h/tau) */
} ModelScratch;

/* X(name, value reference, type, causality, variability, start); value references 0, 1, 2, ...  The
 * independent variable "time" of the FMI 3.0 model description is not in the table: model_common.c
 * gives it the value reference after the last (8) and answers it with the FMU's time. */
#define MODEL_VARIABLES(X)                             \
    X(fmi_status, 0, Int32, Local, Discrete, 0)        \
    X(tau, 1, Float64, Parameter, Fixed, 1.0)          \
    X(gain, 2, Float64, Parameter, Tunable, 1.0)       \
    X(n, 3, Int32, Parameter, Fixed, 0)                \
    X(label, 4, String, Parameter, Fixed, "toy")       \
    X(u, 5, Float64, Input, Continuous, 0.0)           \
    X(y, 6, Float64, Output, Continuous, 0.0)          \
    X(y_gain, 7, Float64, Output, Continuous, 0.0)

#endif /* TOY_CONFIG_H */
