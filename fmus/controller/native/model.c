/*
 * model.c of the native controller.fmu: the equations of auv_cosim.controller.Controller in C.
 *
 * At exitInitializationMode the design is computed from the parameters, as the Python controller
 * does in its constructor: the linear model (Eqs. 10, 14-16) of the hydro-scaled vehicle, the two
 * AREs of LQG/LTR (Eqs. 21, 23), for kind = fw_lqg the frequency-weighted design (Sec. 5.3,
 * Appendix B), the internal estimator for output feedback, and the speed loop's surge trim.  Each
 * doStep then runs Controller.step: beta = sat(K x_hat) (Eq. 20) from the inputs x_hat (state
 * feedback) or from the internal estimator driven by the measured altitude deviation (output
 * feedback), or the FW-LQG runtime; then the PI speed loop on nu.  propeller_moment_model = 1 (LQG/LTR):
 * the internal estimator's model has the propeller's pitch moment at the trim, and the law holds the trim
 * of linearisation.propeller_moment_trim, beta = sat(K x_hat + (beta_0 - K x_0)).
 */
#include <math.h>
#include <string.h>

#include "auv_linearisation.h"
#include "model.h"

/* kind = nmpc (auv_cosim.nmpc) is not in the native build: the kind check refuses it; its outputs solve_time and
 * nmpc_fallbacks stay 0 here */
static const char *const KIND_NAMES[] = {"lqg_ltr", "fw_lqg"};

static AuvDesignParams design_of(const ModelVariables *v)
{
    AuvDesignParams d = {v->u0, v->R_c, v->R_o, v->A_d, v->G_d, v->hydro_scale};
    return d;
}

void model_reset(ModelInstance *m)
{
    memset(&m->data.h, 0, sizeof m->data.h);
    auv_filter_cache_clear(&m->scratch.estimator_filters);
    auv_filter_cache_clear(&m->scratch.fw_filters);
}

void model_calculate_initial(ModelInstance *m)
{
    /* nu is calculated: the surge trim at the current parameters (the start value until they allow one) */
    ModelVariables *v = &m->data.v;
    AuvVehicle p;
    AUV_VEHICLE_FROM_VARIABLES(&p, v);
    char why[AUV_WHY];
    double nu0;
    if (!auv_vehicle_validate(&p, why, sizeof why) && !auv_trim_propeller_rate(&p, v->u0, &nu0, why, sizeof why)) {
        double nu_max = v->nu_max;
        v->nu = isfinite(nu_max) && nu_max > 0.0 ? auv_saturate(nu0, nu_max) : nu0;
    }
    v->beta = 0.0;
    v->beta_unsaturated = 0.0;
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

    h->kind = -1;
    for (int k = 0; k < 2; k++)
        if (strcmp(v->kind, KIND_NAMES[k]) == 0) h->kind = k;
    if (h->kind < 0) {
        model_error(m, "invalid parameter: controller kind '%s' is not one of lqg_ltr, fw_lqg", v->kind);
        return Error;
    }
    if (v->output_feedback != 0 && v->output_feedback != 1) {
        model_error(m, "invalid parameter: controller parameter output_feedback=%d must be 0 or 1",
                    (int)v->output_feedback);
        return Error;
    }
    int mode = auv_estimator_mode(v->estimator_mode);
    if (mode < 0) {
        model_error(m, "invalid parameter: controller parameter estimator_mode='%s' is not one of linear, paper_ekf, "
                       "full_ekf", v->estimator_mode);
        return Error;
    }
    if (!(isfinite(v->beta_max) && v->beta_max > 0.0)) {
        model_error(m, "invalid parameter: beta_max=%.17g must be > 0 rad", v->beta_max);
        return Error;
    }
    /* EstimatorModelParams.validate (in state feedback too, as the Python controller) */
    if (auv_check_propeller_moment_model((int)v->propeller_moment_model, why)) {
        model_error(m, "invalid parameter: %s", why);
        return Error;
    }
    h->beta_max = v->beta_max;
    h->output_feedback = v->output_feedback || h->kind == KIND_FW_LQG;

    /* lqg_ltr_design: the controller's model has its hydrodynamics scaled by hydro_scale */
    AuvVehicle vehicle, model_vehicle;
    AUV_VEHICLE_FROM_VARIABLES(&vehicle, v);
    AuvDesignParams design = design_of(v);
    AuvModel model;
    AuvGains gains;
    if (auv_lqg_ltr_design(&vehicle, &design, &model_vehicle, &model, &gains, &m->scratch.ws, why))
        return refuse(m, why);
    memcpy(h->K, gains.K, sizeof h->K);

    if (h->kind == KIND_FW_LQG) {
        AuvFrequencyWeights weights = {v->fw_k1, v->fw_a1, v->fw_b1, v->fw_k2, v->fw_a2, v->fw_b2};
        if (auv_weight_filters(&weights, &h->f1, &h->f3, why)) return refuse(m, why);
        auv_augmented_model(&model, &h->f1, &h->f3, &h->augmented);
        if (auv_lqg_ltr_gains(&h->augmented, design.R_c, design.R_o, &h->fw, &m->scratch.ws, why))
            return refuse(m, why);
    } else if (h->output_feedback) {
        /* the propeller's moment at the trim the speed loop holds (the unscaled vehicle's, docs/modelling.md) */
        double bias[AUV_N] = {0.0};
        int use_bias;
        if (auv_estimator_model_bias(&vehicle, design.u0, (int)v->propeller_moment_model, bias, &use_bias, why))
            return refuse(m, why);
        AuvGating gating = {v->innovation_gate, v->max_consecutive_rejections};
        if (auv_estimator_init(&h->estimator, &model_vehicle, &model, gains.Q_o, design.R_o, mode, &gating,
                               use_bias ? bias : NULL, why))
            return refuse(m, why);
    }

    /* SpeedLoop around the surge trim of the (unscaled) vehicle at u0 */
    if (!(isfinite(v->k_p) && v->k_p >= 0.0) || !(isfinite(v->k_i) && v->k_i >= 0.0)) {
        model_error(m, "invalid parameter: speed-loop parameter %s=%.17g must be >= 0",
                    isfinite(v->k_p) && v->k_p >= 0.0 ? "k_i" : "k_p",
                    isfinite(v->k_p) && v->k_p >= 0.0 ? v->k_i : v->k_p);
        return Error;
    }
    if (!(isfinite(v->nu_max) && v->nu_max > 0.0)) {
        model_error(m, "invalid parameter: speed-loop parameter nu_max=%.17g must be > 0", v->nu_max);
        return Error;
    }
    if (auv_trim_propeller_rate(&vehicle, design.u0, &h->nu_trim, why, sizeof why)) return refuse(m, why);
    /* beta_0 - K x_0 of the propeller-moment trim of the model's vehicle at the speed loop's propeller rate
     * (linearisation.propeller_moment_trim); 0: the paper's law beta = K x_hat */
    h->beta_offset = 0.0;
    if (v->propeller_moment_model && h->kind != KIND_FW_LQG) {
        double x_0[AUV_N], beta_0;
        if (auv_propeller_moment_trim(&model_vehicle, design.u0, h->nu_trim, x_0, &beta_0, why))
            return refuse(m, why);
        double k_x0 = 0.0; /* float(K @ x_0) */
        for (int i = 0; i < AUV_N; i++) k_x0 += h->K[i] * x_0[i];
        h->beta_offset = beta_0 - k_x0;
    }
    h->u0 = design.u0;
    h->k_p = v->k_p;
    h->k_i = v->k_i;
    h->nu_max = v->nu_max;
    h->integral = 0.0;
    h->designed = 1;
    v->beta = 0.0;
    v->beta_unsaturated = 0.0;
    v->nu = h->nu_trim;
    return OK;
}

/* FwLqgController.step: beta (rad, unsaturated) after a step h with the newest deviation y. */
static int fw_step(ModelInstance *m, double h_step, double y, int valid, double *beta, char *why)
{
    ModelHidden *h = &m->data.h;
    const AuvModel *a = &h->augmented;
    const AuvSampledFilter *f =
        auv_filter_for(&m->scratch.fw_filters, a, h->fw.Q_o, h->fw.R_o, &h->f3, NULL, h_step, &m->scratch.ws, why);
    if (!f) return 1;
    int n = a->n, n3 = h->f3.n;
    double prior[AUV_MAX_STATES];
    for (int i = 0; i < n; i++) {
        double acc = 0.0;
        for (int j = 0; j < n; j++) acc += f->Phi[i * n + j] * h->fw_x_hat[j];
        prior[i] = acc + f->Gamma[i] * h->fw_u_bar;
    }
    if (valid) {
        double predicted = 0.0;
        for (int i = 0; i < n; i++) predicted += a->C[i] * prior[i];
        h->fw_innovation = y - predicted;
        for (int i = 0; i < n; i++) h->fw_x_hat[i] = prior[i] + f->L[i] * h->fw_innovation;
    } else {
        h->fw_innovation = 0.0;
        memcpy(h->fw_x_hat, prior, (size_t)n * sizeof(double));
    }
    double x3[2] = {0.0, 0.0};
    for (int i = 0; i < n3; i++) {
        double acc = 0.0;
        for (int j = 0; j < n3; j++) acc += f->Phi3[i * n3 + j] * h->fw_x3[j];
        x3[i] = acc + f->Gamma3[i] * h->fw_u_bar;
    }
    memcpy(h->fw_x3, x3, sizeof x3);
    double u_bar = 0.0;
    for (int i = 0; i < n; i++) u_bar += h->fw.K[i] * h->fw_x_hat[i];
    h->fw_u_bar = u_bar;
    double c3x3 = 0.0;
    for (int i = 0; i < n3; i++) c3x3 += h->f3.C[i] * h->fw_x3[i];
    *beta = c3x3 + h->f3.D * h->fw_u_bar; /* Eq. (37) */
    return 0;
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
    int valid = v->altitude_valid >= 0.5;
    double beta_unsaturated;
    if (h->kind == KIND_FW_LQG) {
        if (fw_step(m, step, v->altitude_deviation, valid, &beta_unsaturated, why)) {
            model_error(m, "step at t=%.17g s refused: %s", m->time, why);
            return Error;
        }
    } else {
        double x[AUV_N] = {v->w_hat, v->q_hat, v->theta_hat, v->k_hat, v->x_f_hat};
        if (h->output_feedback) {
            if (auv_estimator_step(&h->estimator, step, v->beta, v->altitude_deviation, valid,
                                   &m->scratch.estimator_filters, &m->scratch.ws, why)) {
                model_error(m, "step at t=%.17g s refused: %s", m->time, why);
                return Error;
            }
            memcpy(x, h->estimator.x_hat, sizeof x);
        }
        /* wing_angle: the five products summed left to right */
        beta_unsaturated = h->K[0] * x[0] + h->K[1] * x[1] + h->K[2] * x[2] + h->K[3] * x[3] + h->K[4] * x[4];
        /* skipped at 0, so that the paper's law keeps its exact floating-point sum */
        if (h->beta_offset != 0.0) beta_unsaturated += h->beta_offset;
    }
    v->beta_unsaturated = beta_unsaturated;
    v->beta = auv_saturate(beta_unsaturated, h->beta_max);
    /* SpeedLoop.step */
    double error = h->u0 - v->u;
    h->integral += error * step;
    v->nu = auv_saturate(h->nu_trim + h->k_p * error + h->k_i * h->integral, h->nu_max);
    return OK;
}

int model_validate_hidden(const ModelData *d)
{
    const ModelHidden *h = &d->h;
    if (h->designed != 0 && h->designed != 1) return 0;
    if (!h->designed) return 1; /* nothing of the hidden state is used before the design */
    if ((h->kind != KIND_LQG_LTR && h->kind != KIND_FW_LQG) || (h->output_feedback != 0 && h->output_feedback != 1))
        return 0;
    double scalars[] = {h->beta_max, h->u0, h->nu_trim, h->k_p, h->k_i, h->nu_max, h->integral, h->fw_u_bar,
                        h->fw_innovation, h->beta_offset};
    for (size_t i = 0; i < sizeof scalars / sizeof scalars[0]; i++)
        if (!isfinite(scalars[i])) return 0;
    if (!(h->beta_max > 0.0 && h->nu_max > 0.0)) return 0;
    if (h->kind == KIND_FW_LQG) {
        if (h->f1.n < 0 || h->f1.n > 1 || h->f3.n < 0 || h->f3.n > 2 ||
            h->augmented.n != h->f3.n + AUV_N + h->f1.n || !auv_model_valid(&h->augmented) ||
            h->fw.n != h->augmented.n)
            return 0;
        for (int i = 0; i < h->augmented.n; i++)
            if (!isfinite(h->fw_x_hat[i]) || !isfinite(h->fw.K[i])) return 0;
    } else if (h->output_feedback && !auv_estimator_valid(&h->estimator)) {
        return 0;
    }
    return 1;
}
