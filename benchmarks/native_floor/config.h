/*
 * config.h of the benchmark's do-nothing FMUs: any component's variables (the generated variables.h),
 * no hidden state to speak of.  benchmarks/run_benchmarks.py builds plant, estimator and controller
 * FMUs with this model (orchestrator.native_build.build_native_fmu(..., model_dir=this folder)) to
 * measure what the master and the FMI calls cost without any equations: the floor of a native loop.
 */
#ifndef CONFIG_H
#define CONFIG_H

#include "variables.h"

#define MODEL_STATE_VERSION 1

typedef struct {
    long long steps;
} ModelHidden;

typedef struct {
    int unused;
} ModelScratch;

#endif /* CONFIG_H */
