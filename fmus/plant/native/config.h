/*
 * config.h of the native plant.fmu: its variables (the generated variables.h, from
 * auv_cosim.parameters.SCHEMAS["plant"] and the pythonfmu plant's inputs and outputs) and its hidden
 * state: what auv_cosim.plant.Plant.get_state holds (the vehicle state, the closest point's warm
 * start, the plant's time, both generators, the fault processes; the measurement is in the outputs),
 * plus what follows from the parameters (the vehicle's constants, the floor profile with the random
 * floor's terms), so that an FMU state is complete by itself.
 *
 * Not in the state (ModelScratch, the instance's work space): the ziggurat tables (constants), the
 * altimeter's scan buffers and the CSV floor's spline table, which follows from csv_path and is read
 * at exitInitializationMode; a restored state of another csv_path is refused at doStep.
 */
#ifndef CONFIG_H
#define CONFIG_H

#include "variables.h"

#include "auv_altimeter.h"
#include "auv_dynamics.h"
#include "auv_faults.h"
#include "auv_random.h"
#include "auv_seabed.h"

/* Bump when ModelHidden changes: a serialised state of another layout is refused. */
#define MODEL_STATE_VERSION 1

typedef struct {
    int initialized;  /* exitInitializationMode succeeded */
    double state[6];  /* u, w, q, x_c, z_c, theta_c */
    int has_closest;  /* closest_x is set (None before the first reading) */
    double closest_x; /* warm start of the closest-point search (m) */
    double time;      /* Plant.time: the sum of the steps (s) */
    AuvPcg64 noise;   /* Plant.rng: default_rng(seed) */
    AuvFaultState faults;
    AuvFaultConfig fault_config;
    AuvDynamics dynamics;
    AuvProfile profile;
} ModelHidden;

typedef struct {
    AuvZiggurat ziggurat;
    AuvFloor floor;
    AuvSpline spline;
} ModelScratch;

#endif /* CONFIG_H */
