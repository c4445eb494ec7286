/*
 * auv_faults.c: AltimeterFaults of auv_cosim/faults.py in C (auv_faults.h).
 */
#include <math.h>

#include "auv_altimeter.h"
#include "auv_faults.h"

void auv_faults_init(AuvFaultConfig *c, AuvFaultState *s, double sample_period, double max_range, double dropout_rate,
                     double dropout_mean_duration, double dropout_start, double dropout_duration,
                     double outlier_probability, double outlier_magnitude, long fault_seed)
{
    c->sample_period = sample_period;
    c->max_range = max_range;
    c->dropout_rate = dropout_rate;
    c->dropout_mean_duration = dropout_mean_duration;
    c->outlier_probability = outlier_probability;
    c->outlier_magnitude = outlier_magnitude;
    c->window_lo = dropout_start - AUV_TIME_TOLERANCE;
    c->window_hi = dropout_start + dropout_duration - AUV_TIME_TOLERANCE;
    auv_pcg64_seed(&s->rng, (uint64_t)fault_seed);
    s->dropout_until = -INFINITY;
    s->last_sample_index = -1.0;
}

void auv_faults_advance(const AuvFaultConfig *c, AuvFaultState *s, const AuvZiggurat *z, double time, double h)
{
    if (c->dropout_rate > 0.0 && time >= s->dropout_until) {
        if (auv_random_double(&s->rng) < -expm1(-c->dropout_rate * h))
            s->dropout_until = time + c->dropout_mean_duration * auv_standard_exponential(&s->rng, z);
    }
}

int auv_faults_is_sample_instant(const AuvFaultConfig *c, AuvFaultState *s, double time, int *error)
{
    double period = c->sample_period;
    if (period <= 0.0) return 1;
    double value = time / period + AUV_TIME_TOLERANCE;
    if (isnan(value) || isinf(value)) {
        *error = isnan(value) ? AUV_MATH_NAN_TO_INT : AUV_MATH_INF_TO_INT;
        return -1;
    }
    double index = floor(value);
    if (index > s->last_sample_index) {
        s->last_sample_index = index;
        return 1;
    }
    return 0;
}

static int in_dropout(const AuvFaultConfig *c, const AuvFaultState *s, double time)
{
    return time < s->dropout_until || (c->window_lo <= time && time < c->window_hi);
}

int auv_faults_corrupt(const AuvFaultConfig *c, AuvFaultState *s, double time, double altitude, double measured,
                       double *out)
{
    *out = measured;
    if (in_dropout(c, s, time) || (c->max_range > 0.0 && altitude > c->max_range)) return 0;
    if (c->outlier_probability > 0.0 && auv_random_double(&s->rng) < c->outlier_probability) {
        double spike = auv_random_double(&s->rng) < 0.5 ? c->outlier_magnitude : -c->outlier_magnitude;
        *out = measured + spike;
    }
    return 1;
}

int auv_faults_valid(const AuvFaultConfig *c, const AuvFaultState *s)
{
    const double values[] = {c->sample_period, c->max_range, c->dropout_rate, c->dropout_mean_duration,
                             c->outlier_probability, c->outlier_magnitude, c->window_lo, c->window_hi};
    for (unsigned i = 0; i < sizeof values / sizeof values[0]; i++)
        if (!isfinite(values[i])) return 0;
    if (!auv_pcg64_valid(&s->rng)) return 0;
    if (isnan(s->dropout_until) || s->dropout_until == INFINITY) return 0;
    double k = s->last_sample_index;
    return isfinite(k) && k >= -1.0 && k == floor(k);
}
