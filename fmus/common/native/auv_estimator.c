/*
 * auv_estimator.c: StateEstimator of auv_cosim/estimation.py in C (see auv_estimator.h).  Loops and
 * sums run in the order of the library's compiled kernels (estimator_rates, _propagate_estimate,
 * estimator_jacobian, _matmul, ekf_covariance_prior, joseph_update).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "auv_estimator.h"

#define N AUV_N
#define IDX(i, j) ((i) * N + (j))
#define SUBSTEPS 2 /* RK4 substeps per communication step of the EKF prediction */

int auv_estimator_mode(const char *name)
{
    if (strcmp(name, "linear") == 0) return AUV_LINEAR;
    if (strcmp(name, "paper_ekf") == 0) return AUV_PAPER_EKF;
    if (strcmp(name, "full_ekf") == 0) return AUV_FULL_EKF;
    return -1;
}

int auv_gating_validate(const AuvGating *g, char *why)
{
    if (!(isfinite(g->innovation_gate) && g->innovation_gate >= 0.0)) {
        snprintf(why, AUV_WHY, "estimator parameter innovation_gate=%.17g must be >= 0 (0: off)", g->innovation_gate);
        return 1;
    }
    if (g->max_consecutive_rejections < 1) {
        snprintf(why, AUV_WHY, "estimator parameter max_consecutive_rejections=%ld must be an integer >= 1",
                 (long)g->max_consecutive_rejections);
        return 1;
    }
    return 0;
}

int auv_estimator_init(AuvEstimator *e, const AuvVehicle *vehicle, const AuvModel *model, const double *Q_o,
                       double R_o, int mode, const AuvGating *gating, const double *bias, char *why)
{
    if (mode < AUV_LINEAR || mode > AUV_FULL_EKF) {
        snprintf(why, AUV_WHY, "estimator mode %d is not one of linear, paper_ekf, full_ekf", mode);
        return 1;
    }
    if (auv_gating_validate(gating, why)) return 1;
    memset(e, 0, sizeof *e);
    e->mode = mode;
    e->model = *model;
    memcpy(e->Q_o, Q_o, sizeof e->Q_o);
    e->R_o = R_o;
    e->gate = gating->innovation_gate;
    e->max_consecutive_rejections = gating->max_consecutive_rejections;
    double minv[4];
    auv_heave_pitch_inertia_inverse(vehicle, minv);
    const double *A = model->A;
    if (bias) {
        e->has_bias = 1;
        memcpy(e->bias, bias, sizeof e->bias);
    }
    double c[13] = {A[IDX(0, 0)], A[IDX(0, 1)], A[IDX(1, 0)], A[IDX(1, 1)], minv[0], minv[1], minv[2], minv[3],
                    A[IDX(2, 4)], model->u0, A[IDX(4, 4)], e->bias[0], e->bias[1]};
    memcpy(e->constants, c, sizeof c);
    e->wing = auv_wing_constants(vehicle);
    return 0;
}

/* estimator_rates: Eqs. (26)-(27), (w', q', theta', k', x_f'). */
static void estimator_rates(const double *c, double w, double q, double th, double xf, const AuvWingTerms *wing,
                            double out[N])
{
    double a00 = c[0], a01 = c[1], a10 = c[2], a11 = c[3], m00 = c[4], m01 = c[5], m10 = c[6], m11 = c[7];
    double c_f = c[8], u0 = c[9], a_f = c[10], b_w = c[11], b_q = c[12];
    AuvForce f = auv_wing_kernel(wing, u0, w);
    out[0] = a00 * w + a01 * q + m00 * f.z + m01 * f.m + b_w;
    out[1] = a10 * w + a11 * q + m10 * f.z + m11 * f.m + b_q;
    out[2] = q + c_f * xf;
    out[3] = u0 * sin(th) - w * cos(th);
    out[4] = a_f * xf;
}

/* _propagate_estimate: RK4 over h in SUBSTEPS equal steps, beta (in `wing`) held. */
static void propagate(const double *c, const AuvWingTerms *wing, const double x[N], double h, double out[N])
{
    double dt = h / SUBSTEPS, half = 0.5 * dt, sixth = dt / 6.0;
    double x0 = x[0], x1 = x[1], x2 = x[2], x3 = x[3], x4 = x[4];
    double a[N], b[N], k[N], d[N];
    for (int step = 0; step < SUBSTEPS; step++) {
        estimator_rates(c, x0, x1, x2, x4, wing, a);
        estimator_rates(c, x0 + half * a[0], x1 + half * a[1], x2 + half * a[2], x4 + half * a[4], wing, b);
        estimator_rates(c, x0 + half * b[0], x1 + half * b[1], x2 + half * b[2], x4 + half * b[4], wing, k);
        estimator_rates(c, x0 + dt * k[0], x1 + dt * k[1], x2 + dt * k[2], x4 + dt * k[4], wing, d);
        x0 = x0 + sixth * (a[0] + 2.0 * b[0] + 2.0 * k[0] + d[0]);
        x1 = x1 + sixth * (a[1] + 2.0 * b[1] + 2.0 * k[1] + d[1]);
        x2 = x2 + sixth * (a[2] + 2.0 * b[2] + 2.0 * k[2] + d[2]);
        x3 = x3 + sixth * (a[3] + 2.0 * b[3] + 2.0 * k[3] + d[3]);
        x4 = x4 + sixth * (a[4] + 2.0 * b[4] + 2.0 * k[4] + d[4]);
    }
    out[0] = x0, out[1] = x1, out[2] = x2, out[3] = x3, out[4] = x4;
}

/* estimator_jacobian: df/dx at (w, theta), analytic. */
static void jacobian(const double *c, const AuvWingTerms *wing, double w, double th, double jac[N * N])
{
    double a00 = c[0], a01 = c[1], a10 = c[2], a11 = c[3], m00 = c[4], m01 = c[5], m10 = c[6], m11 = c[7];
    double c_f = c[8], u0 = c[9], a_f = c[10];
    double dz, dm;
    auv_wing_kernel_dw(wing, u0, w, &dz, &dm);
    memset(jac, 0, N * N * sizeof(double));
    jac[IDX(0, 0)] = a00 + (m00 * dz + m01 * dm);
    jac[IDX(0, 1)] = a01;
    jac[IDX(1, 0)] = a10 + (m10 * dz + m11 * dm);
    jac[IDX(1, 1)] = a11;
    jac[IDX(2, 1)] = 1.0;
    jac[IDX(2, 4)] = c_f;
    jac[IDX(3, 0)] = -cos(th);
    jac[IDX(3, 2)] = u0 * cos(th) + w * sin(th);
    jac[IDX(4, 4)] = a_f;
}

/* _matmul: out = a b for 5 x 5 (b_transposed: b^T), sums in k order. */
static void matmul(const double *a, const double *b, int b_transposed, double *out)
{
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) {
            double acc = 0.0;
            for (int k = 0; k < N; k++) acc += a[IDX(i, k)] * (b_transposed ? b[IDX(j, k)] : b[IDX(k, j)]);
            out[IDX(i, j)] = acc;
        }
}

/* ekf_covariance_prior (Eq. 28): Phi P Phi^T + Q_d, Phi the 3rd-order series of e^{F h}. */
static void covariance_prior(const double *c, const AuvWingTerms *wing, double w, double th, const double *p,
                             const double *q_d, double h, double *out)
{
    double fh[N * N], inner[N * N], t[N * N], phi[N * N], phi_p[N * N];
    jacobian(c, wing, w, th, fh);
    for (int i = 0; i < N * N; i++) fh[i] *= h;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) inner[IDX(i, j)] = 0.5 * (i == j ? 1.0 : 0.0) + fh[IDX(i, j)] / 6.0;
    matmul(fh, inner, 0, t);
    for (int i = 0; i < N; i++) t[IDX(i, i)] += 1.0; /* eye + ...: adding 0 to the others is exact */
    matmul(fh, t, 0, phi);
    for (int i = 0; i < N; i++) phi[IDX(i, i)] += 1.0;
    matmul(phi, p, 0, phi_p);
    matmul(phi_p, phi, 1, out);
    for (int i = 0; i < N * N; i++) out[i] += q_d[i];
}

/* joseph_update: gain P_prior C^T / S and the symmetrised Joseph-form posterior (C = e_4). */
static void joseph_update(const double *p_prior, double s, double r_d, double gain[N], double *p_post)
{
    double ikc[N * N], t[N * N], p[N * N];
    for (int i = 0; i < N; i++) gain[i] = p_prior[IDX(i, 3)] / s;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) ikc[IDX(i, j)] = (i == j ? 1.0 : 0.0) - (j == 3 ? gain[i] : 0.0);
    matmul(ikc, p_prior, 0, t);
    matmul(t, ikc, 1, p);
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) p[IDX(i, j)] += gain[i] * gain[j] * r_d;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) p_post[IDX(i, j)] = 0.5 * (p[IDX(i, j)] + p[IDX(j, i)]);
}

/* Phi P Phi^T + Q_d for the gate's covariance over missed updates. */
static void missed_prior(const AuvSampledFilter *f, const double *p, double *out)
{
    double phi_p[N * N];
    matmul(f->Phi, p, 0, phi_p);
    matmul(phi_p, f->Phi, 1, out);
    for (int i = 0; i < N * N; i++) out[i] += f->Q_d[i];
}

int auv_estimator_step(AuvEstimator *e, double h, double beta, double y, int valid, AuvFilterCache *filters,
                       LaWorkspace *ws, char *why)
{
    if (!(isfinite(beta) && (isfinite(y) || !valid))) {
        snprintf(why, AUV_WHY, "estimator input not finite: beta=%g, altitude_deviation=%g", beta, y);
        return 1;
    }
    const AuvSampledFilter *f =
        auv_filter_for(filters, &e->model, e->Q_o, e->R_o, NULL, e->has_bias ? e->bias : NULL, h, ws, why);
    if (!f) return 1;
    double prior[N], p_prior[N * N], s;
    int have_p_prior = 0;
    AuvWingTerms wing = auv_wing_input_terms(&e->wing, beta);
    if (e->mode == AUV_LINEAR) {
        for (int i = 0; i < N; i++) { /* linear_prediction: Phi x + Gamma beta */
            double acc = f->Gamma[i] * beta;
            for (int j = 0; j < N; j++) acc += f->Phi[IDX(i, j)] * e->x_hat[j];
            prior[i] = acc;
        }
        if (e->has_bias) /* prior += _bias_step(h) */
            for (int i = 0; i < N; i++) prior[i] += f->Gamma_b[i];
    } else {
        propagate(e->constants, &wing, e->x_hat, h, prior);
    }
    if (e->mode == AUV_FULL_EKF) {
        if (!e->has_P) { /* the steady-state posterior of the sampled filter */
            double scale = f->P_prior[IDX(3, 3)] + f->R_d;
            for (int i = 0; i < N; i++)
                for (int j = 0; j < N; j++) e->P[IDX(i, j)] = f->P_prior[IDX(i, j)] - f->L[i] * f->L[j] * scale;
            e->has_P = 1;
        }
        covariance_prior(e->constants, &wing, e->x_hat[0], e->x_hat[2], e->P, f->Q_d, h, p_prior);
        have_p_prior = 1;
        s = p_prior[IDX(3, 3)] + f->R_d;
    } else if (!e->has_p_missed) {
        s = f->S;
    } else {
        missed_prior(f, e->p_missed, p_prior);
        have_p_prior = 1;
        s = p_prior[IDX(3, 3)] + f->R_d;
    }

    int accept = 0;
    double innovation = 0.0;
    if (!valid) {
        e->invalid_count++;
        e->innovation = 0.0;
        e->normalised_innovation = 0.0;
    } else {
        innovation = y - prior[3];
        e->innovation = innovation;
        e->normalised_innovation = innovation / sqrt(s);
        if (e->gate > 0.0 && innovation * innovation > e->gate * s &&
            e->consecutive_rejections < e->max_consecutive_rejections) {
            e->rejected_count++;
            e->consecutive_rejections++;
        } else {
            accept = 1;
            e->consecutive_rejections = 0;
        }
    }

    if (accept) {
        double full_gain[N];
        const double *gain = f->L;
        if (e->mode == AUV_FULL_EKF) {
            joseph_update(p_prior, s, f->R_d, full_gain, e->P);
            gain = full_gain;
        } else {
            e->has_p_missed = 0;
        }
        for (int i = 0; i < N; i++) e->x_hat[i] = prior[i] + gain[i] * innovation;
    } else {
        if (e->mode == AUV_FULL_EKF) {
            for (int i = 0; i < N; i++)
                for (int j = 0; j < N; j++) e->P[IDX(i, j)] = 0.5 * (p_prior[IDX(i, j)] + p_prior[IDX(j, i)]);
        } else {
            memcpy(e->p_missed, have_p_prior ? p_prior : f->P_prior, sizeof e->p_missed);
            e->has_p_missed = 1;
        }
        memcpy(e->x_hat, prior, sizeof e->x_hat);
    }
    return 0;
}

double auv_estimator_f_hat(const AuvEstimator *e) { return e->constants[8] * e->x_hat[4]; }

int auv_estimator_valid(const AuvEstimator *e)
{
    if (e->mode < AUV_LINEAR || e->mode > AUV_FULL_EKF || e->model.n != N || !auv_model_valid(&e->model)) return 0;
    if (e->has_bias != 0 && e->has_bias != 1) return 0;
    for (int i = 0; i < N; i++)
        if (!isfinite(e->bias[i]) || (!e->has_bias && e->bias[i] != 0.0)) return 0;
    if (e->constants[11] != e->bias[0] || e->constants[12] != e->bias[1]) return 0;
    return 1;
}
