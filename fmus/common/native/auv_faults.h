/*
 * auv_faults.h: the altimeter faults of auv_cosim/faults.py (AltimeterFaults) in C: the sample clock
 * (sample and hold), the range limit, random dropouts (Poisson onsets, exponential durations), the
 * scheduled dropout window and outliers, drawn from their own generator (fault_seed) as the Python
 * class draws them, draw for draw (docs/faults.md).
 */
#ifndef AUV_FAULTS_H
#define AUV_FAULTS_H

#include "auv_random.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

#define AUV_TIME_TOLERANCE 1e-9 /* faults.TIME_TOLERANCE (s) */

typedef struct {
    double sample_period, max_range, dropout_rate, dropout_mean_duration, outlier_probability, outlier_magnitude;
    double window_lo, window_hi; /* the scheduled window [start, start + duration), each less the tolerance */
} AuvFaultConfig;

/* The fault processes' state (AltimeterFaults.get_state): part of the FMU state. */
typedef struct {
    AuvPcg64 rng;
    double dropout_until;     /* end of the current random dropout (s); -inf: none */
    double last_sample_index; /* index of the last sample instant taken (an integer; -1: none yet) */
} AuvFaultState;

void auv_faults_init(AuvFaultConfig *c, AuvFaultState *s, double sample_period, double max_range, double dropout_rate,
                     double dropout_mean_duration, double dropout_start, double dropout_duration,
                     double outlier_probability, double outlier_magnitude, long fault_seed);

/* advance: the random dropout process over the step (time - h, time]. */
void auv_faults_advance(const AuvFaultConfig *c, AuvFaultState *s, const AuvZiggurat *z, double time, double h);

/* is_sample_instant: 1 or 0; -1 (math.floor would raise: *error set to an AuvMathError) */
int auv_faults_is_sample_instant(const AuvFaultConfig *c, AuvFaultState *s, double time, int *error);

/* corrupt: 1 (valid, the return in *out) or 0 (invalid; *out = measured). */
int auv_faults_corrupt(const AuvFaultConfig *c, AuvFaultState *s, double time, double altitude, double measured,
                       double *out);

int auv_faults_valid(const AuvFaultConfig *c, const AuvFaultState *s);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_FAULTS_H */
