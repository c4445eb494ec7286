/*
 * model.c of the native estimator.fmu: auv_cosim.parameters.make_estimator and
 * StateEstimator.step in C.  At exitInitializationMode: the LQG/LTR design of the hydro-scaled
 * vehicle (its filter weights Q_o = B B^T + G G^T, R_o, Eq. 23) and the estimator in the chosen mode;
 * each doStep predicts over the step with the applied beta held and updates with the measured
 * altitude deviation when it is a new valid sample (the gate may reject it).  One C implementation
 * with the controller's internal estimator (auv_estimator.c).  propeller_moment_model = 1: the model's
 * rates get the propeller's pitch moment at the trim (auv_propeller_moment_bias of the unscaled vehicle).
 */
#include <math.h>
#include <string.h>

#include "model.h"

void model_reset(ModelInstance *m)
{
    memset(&m->data.h, 0, sizeof m->data.h);
    auv_filter_cache_clear(&m->scratch.filters);
}

static void set_outputs(ModelInstance *m)
{
    ModelVariables *v = &m->data.v;
    const AuvEstimator *e = &m->data.h.estimator;
    v->w_hat = e->x_hat[0];
    v->q_hat = e->x_hat[1];
    v->theta_hat = e->x_hat[2];
    v->k_hat = e->x_hat[3];
    v->x_f_hat = e->x_hat[4];
    v->f_hat = auv_estimator_f_hat(e);
    v->innovation = e->innovation;
    v->normalised_innovation = e->normalised_innovation;
    v->rejected_count = (double)e->rejected_count;
    v->invalid_count = (double)e->invalid_count;
}

void model_calculate_initial(ModelInstance *m)
{
    /* before the first step the estimate is zero whatever the parameters */
    ModelVariables *v = &m->data.v;
    v->w_hat = v->q_hat = v->theta_hat = v->k_hat = v->x_f_hat = v->f_hat = 0.0;
    v->innovation = v->normalised_innovation = v->rejected_count = v->invalid_count = 0.0;
}

static Status refuse(ModelInstance *m, const char *why)
{
    model_error(m, "invalid parameter: %s", why);
    m->data.h.designed = 0;
    return Error;
}

Status model_exit_initialization(ModelInstance *m)
{
    ModelVariables *v = &m->data.v;
    ModelHidden *h = &m->data.h;
    char why[AUV_WHY];
    model_reset(m);
    int mode = auv_estimator_mode(v->mode);
    if (mode < 0) {
        model_error(m, "invalid parameter: estimator parameter mode='%s' is not one of linear, paper_ekf, full_ekf",
                    v->mode);
        return Error;
    }
    AuvVehicle vehicle, model_vehicle;
    AUV_VEHICLE_FROM_VARIABLES(&vehicle, v);
    AuvDesignParams design = {v->u0, v->R_c, v->R_o, v->A_d, v->G_d, v->hydro_scale};
    AuvModel model;
    AuvGains gains;
    if (auv_lqg_ltr_design(&vehicle, &design, &model_vehicle, &model, &gains, &m->scratch.ws, why))
        return refuse(m, why);
    /* after the design, as in make_estimator; the propeller's moment at the trim the speed loop holds: the
     * unscaled vehicle's (docs/modelling.md) */
    double bias[AUV_N] = {0.0};
    int use_bias;
    if (auv_estimator_model_bias(&vehicle, design.u0, (int)v->propeller_moment_model, bias, &use_bias, why))
        return refuse(m, why);
    AuvGating gating = {v->innovation_gate, v->max_consecutive_rejections};
    if (auv_estimator_init(&h->estimator, &model_vehicle, &model, gains.Q_o, design.R_o, mode, &gating,
                           use_bias ? bias : NULL, why))
        return refuse(m, why);
    h->designed = 1;
    set_outputs(m);
    return OK;
}

Status model_do_step(ModelInstance *m, double step)
{
    ModelVariables *v = &m->data.v;
    ModelHidden *h = &m->data.h;
    char why[AUV_WHY];
    if (!h->designed) {
        model_error(m, "doStep before a successful initialization");
        return Error;
    }
    if (auv_estimator_step(&h->estimator, step, v->beta, v->altitude_deviation, v->altitude_valid >= 0.5,
                           &m->scratch.filters, &m->scratch.ws, why)) {
        model_error(m, "step at t=%.17g s refused: %s", m->time, why);
        return Error;
    }
    set_outputs(m);
    return OK;
}

int model_validate_hidden(const ModelData *d)
{
    if (d->h.designed != 0 && d->h.designed != 1) return 0;
    return !d->h.designed || auv_estimator_valid(&d->h.estimator);
}
