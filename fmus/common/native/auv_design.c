/*
 * auv_design.c: linear model, LQG/LTR gains, FW-LQG weighting and the sampled filter (see
 * auv_design.h), in the order of operations of the Python library.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "auv_design.h"

#define IDX(n, i, j) ((i) * (n) + (j))

static int refuse(char *why, const char *format, const char *name, double value)
{
    snprintf(why, AUV_WHY, format, name, value);
    return 1;
}

int auv_design_validate(const AuvDesignParams *d, char *why)
{
#define POSITIVE(name) \
    if (!(isfinite(d->name) && d->name > 0.0)) \
        return refuse(why, "design parameter %s=%.17g must be a finite number > 0", #name, d->name);
    POSITIVE(u0) POSITIVE(R_c) POSITIVE(R_o) POSITIVE(G_d) POSITIVE(hydro_scale)
#undef POSITIVE
    if (!(isfinite(d->A_d) && d->A_d < 0.0))
        return refuse(why, "design parameter %s=%.17g must be < 0 (stable disturbance model)", "A_d", d->A_d);
    return 0;
}

int auv_weights_validate(const AuvFrequencyWeights *w, char *why)
{
#define POSITIVE(name) \
    if (!(isfinite(w->name) && w->name > 0.0)) \
        return refuse(why, "frequency-weight parameter %s=%.17g must be > 0", #name, w->name);
    POSITIVE(fw_k1) POSITIVE(fw_a1) POSITIVE(fw_b1) POSITIVE(fw_k2) POSITIVE(fw_a2) POSITIVE(fw_b2)
#undef POSITIVE
    return 0;
}

/* x = M^-1 b for the 2 x 2 M, `columns` right-hand sides (row-major 2 x columns), by LU with partial
 * pivoting as LAPACK's dgesv does it (numpy.linalg.solve). */
static void solve2(const double M[4], int columns, double *b)
{
    double a00 = M[0], a01 = M[1], a10 = M[2], a11 = M[3];
    int swap = fabs(a10) > fabs(a00);
    if (swap) {
        double t0 = a00, t1 = a01;
        a00 = a10, a01 = a11, a10 = t0, a11 = t1;
        for (int k = 0; k < columns; k++) {
            double t = b[k];
            b[k] = b[columns + k];
            b[columns + k] = t;
        }
    }
    double l = a10 / a00;
    double u11 = a11 - l * a01;
    for (int k = 0; k < columns; k++) {
        double y1 = b[columns + k] - l * b[k];
        double x1 = y1 / u11;
        b[columns + k] = x1;
        b[k] = (b[k] - a01 * x1) / a00;
    }
}

void auv_solve2(const double M[4], int columns, double *b) { solve2(M, columns, b); }

static void heave_pitch_inertia(const AuvVehicle *p, double M[4])
{
    M[0] = p->m - p->Z_wdot;
    M[1] = -p->m * p->x_g - p->Z_qdot;
    M[2] = -p->m * p->x_g - p->Z_qdot;
    M[3] = p->I_yy - p->M_qdot;
}

void auv_heave_pitch_inertia_inverse(const AuvVehicle *p, double out[4])
{
    double M[4];
    heave_pitch_inertia(p, M);
    out[0] = 1.0, out[1] = 0.0, out[2] = 0.0, out[3] = 1.0;
    solve2(M, 2, out);
}

int auv_linear_model(const AuvVehicle *p, double u0, double A_d, double G_d, AuvModel *out, char *why)
{
    if (!(isfinite(u0) && u0 > 0.0)) return refuse(why, "%s=%.17g must be > 0 m/s", "u0", u0);
    if (!(isfinite(A_d) && A_d < 0.0))
        return refuse(why, "%s=%.17g must be < 0 (a stable disturbance model)", "A_d", A_d);
    if (!(isfinite(G_d) && G_d > 0.0)) return refuse(why, "%s=%.17g must be > 0", "G_d", G_d);
    double M[4];
    heave_pitch_inertia(p, M);
    /* heave_pitch_matrix: (M_I^p)^-1 u0 [[C_zw, C_zq + s m], [C_mw, C_mq - m x_g]] */
    double coriolis = p->m * p->coriolis_sign;
    double a[4] = {u0 * p->C_zw, u0 * (p->C_zq + coriolis), u0 * p->C_mw, u0 * (p->C_mq - p->m * p->x_g)};
    solve2(M, 2, a);
    /* wing_gains at V = u0 */
    double dyn = 0.5 * p->rho * (p->b_w * p->c_w) * u0 * u0;
    double gamma[2] = {-dyn * (p->C_zow - p->C_xow), dyn * (p->d_aw * (p->C_zow - p->C_xow) - 0.2 * p->c_w * p->C_zow)};
    solve2(M, 1, gamma);
    memset(out, 0, sizeof *out);
    out->n = AUV_N;
    out->u0 = u0;
    double *A = out->A;
    A[IDX(5, 0, 0)] = a[0];
    A[IDX(5, 0, 1)] = a[1];
    A[IDX(5, 1, 0)] = a[2];
    A[IDX(5, 1, 1)] = a[3];
    A[IDX(5, 2, 1)] = 1.0;
    A[IDX(5, 2, 4)] = -A_d; /* C_f = -A_f */
    A[IDX(5, 3, 0)] = -1.0;
    A[IDX(5, 3, 2)] = u0;
    A[IDX(5, 4, 4)] = A_d;
    out->B[0] = gamma[0];
    out->B[1] = gamma[1];
    out->G[4] = G_d;
    out->C[3] = 1.0;
    return 0;
}

void auv_propeller_moment_bias(const AuvVehicle *p, double u0, double nu, double b[AUV_N])
{
    AuvPropellerConstants pc = auv_propeller_constants(p);
    AuvPropellerTerms pt = auv_propeller_input_terms(&pc, nu);
    AuvForce f = auv_propeller_kernel(&pt, u0, 0.0);
    double M[4], zm[2] = {f.z, f.m};
    heave_pitch_inertia(p, M);
    solve2(M, 1, zm);
    for (int i = 0; i < AUV_N; i++) b[i] = 0.0;
    b[0] = zm[0];
    b[1] = zm[1];
}

int auv_check_propeller_moment_model(int propeller_moment_model, char *why)
{
    if (propeller_moment_model == 0 || propeller_moment_model == 1) return 0;
    snprintf(why, AUV_WHY, "parameter propeller_moment_model=%d must be 0 (the paper's estimator model) or 1 "
                           "(with the propeller's pitch moment)", propeller_moment_model);
    return 1;
}

int auv_estimator_model_bias(const AuvVehicle *p, double u0, int propeller_moment_model, double b[AUV_N], int *use,
                             char *why)
{
    *use = 0;
    if (auv_check_propeller_moment_model(propeller_moment_model, why)) return 1;
    if (!propeller_moment_model) return 0;
    double nu0;
    if (auv_trim_propeller_rate(p, u0, &nu0, why, AUV_WHY)) return 1;
    auv_propeller_moment_bias(p, u0, nu0, b);
    *use = 1;
    return 0;
}

int auv_lqg_ltr_gains(const AuvModel *model, double R_c, double R_o, AuvGains *out, LaWorkspace *ws, char *why)
{
    if (!(isfinite(R_c) && R_c > 0.0))
        return refuse(why, "design parameter %s=%.17g must be a finite number > 0", "R_c", R_c);
    if (!(isfinite(R_o) && R_o > 0.0))
        return refuse(why, "design parameter %s=%.17g must be a finite number > 0", "R_o", R_o);
    int n = model->n;
    const double *A = model->A, *B = model->B, *G = model->G, *C = model->C;
    double Q_c[AUV_MAX_STATES * AUV_MAX_STATES], At[AUV_MAX_STATES * AUV_MAX_STATES];
    double P[AUV_MAX_STATES * AUV_MAX_STATES], S[AUV_MAX_STATES * AUV_MAX_STATES];
    memset(out, 0, sizeof *out);
    out->n = n;
    out->R_o = R_o;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            Q_c[IDX(n, i, j)] = C[i] * C[j];
            out->Q_o[IDX(n, i, j)] = B[i] * B[j] + G[i] * G[j];
            At[IDX(n, i, j)] = A[IDX(n, j, i)];
        }
    int status = la_care(n, 1, A, B, Q_c, &R_c, P, ws); /* Eq. (21) */
    if (status != LA_OK) {
        snprintf(why, AUV_WHY,
                 "design refused: Riccati equation (21) has no stabilising solution (%s; is (A, B) stabilisable?)",
                 la_status_text(status));
        return 1;
    }
    status = la_care(n, 1, At, C, out->Q_o, &R_o, S, ws); /* Eq. (23), the dual */
    if (status != LA_OK) {
        snprintf(why, AUV_WHY,
                 "design refused: Riccati equation (23) has no stabilising solution (%s; is (A, C) detectable?)",
                 la_status_text(status));
        return 1;
    }
    for (int j = 0; j < n; j++) { /* K = -(B^T P) / R_c, the paper's beta = K x */
        double acc = 0.0;
        for (int i = 0; i < n; i++) acc += B[i] * P[IDX(n, i, j)];
        out->K[j] = -acc / R_c;
    }
    for (int i = 0; i < n; i++) { /* M = S C^T / R_o */
        double acc = 0.0;
        for (int j = 0; j < n; j++) acc += S[IDX(n, i, j)] * C[j];
        out->M[i] = acc / R_o;
    }
    double closed[AUV_MAX_STATES * AUV_MAX_STATES];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) closed[IDX(n, i, j)] = A[IDX(n, i, j)] + B[i] * out->K[j];
    if (la_is_hurwitz(n, closed, ws) != LA_OK) {
        snprintf(why, AUV_WHY, "design refused: A + B K (Eq. 22) is not stable");
        return 1;
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) closed[IDX(n, i, j)] = A[IDX(n, i, j)] - out->M[i] * C[j];
    if (la_is_hurwitz(n, closed, ws) != LA_OK) {
        snprintf(why, AUV_WHY, "design refused: A - M C (Eq. 24) is not stable");
        return 1;
    }
    return 0;
}

int auv_lqg_ltr_design(const AuvVehicle *vehicle, const AuvDesignParams *design, AuvVehicle *model_vehicle,
                       AuvModel *model, AuvGains *gains, LaWorkspace *ws, char *why)
{
    if (auv_vehicle_validate(vehicle, why, AUV_WHY) || auv_design_validate(design, why)) return 1;
    *model_vehicle = auv_vehicle_scaled(vehicle, design->hydro_scale);
    return auv_linear_model(model_vehicle, design->u0, design->A_d, design->G_d, model, why) ||
           auv_lqg_ltr_gains(model, design->R_c, design->R_o, gains, ws, why);
}

/* lead_lag: F(s) = k (1 + s/a) / (1 + s/b); no state when a == b. */
static AuvFilter lead_lag(double k, double a, double b)
{
    AuvFilter f;
    memset(&f, 0, sizeof f);
    if (a == b) {
        f.D = k;
        return f;
    }
    f.n = 1;
    f.A[0] = -b;
    f.B[0] = 1.0;
    f.C[0] = k * (b / a) * (a - b);
    f.D = k * b / a;
    return f;
}

/* series(first, second): y = second(first(u)), state (x_first, x_second), as control.series. */
static AuvFilter series(const AuvFilter *first, const AuvFilter *second)
{
    AuvFilter s;
    memset(&s, 0, sizeof s);
    int n1 = first->n, n2 = second->n, n = n1 + n2;
    s.n = n;
    for (int i = 0; i < n1; i++)
        for (int j = 0; j < n1; j++) s.A[IDX(n, i, j)] = first->A[IDX(n1, i, j)];
    for (int i = 0; i < n2; i++) {
        for (int j = 0; j < n1; j++) s.A[IDX(n, n1 + i, j)] = second->B[i] * first->C[j];
        for (int j = 0; j < n2; j++) s.A[IDX(n, n1 + i, n1 + j)] = second->A[IDX(n2, i, j)];
    }
    for (int i = 0; i < n1; i++) s.B[i] = first->B[i];
    for (int i = 0; i < n2; i++) s.B[n1 + i] = second->B[i] * first->D;
    for (int j = 0; j < n1; j++) s.C[j] = second->D * first->C[j];
    for (int j = 0; j < n2; j++) s.C[n1 + j] = second->C[j];
    s.D = second->D * first->D;
    return s;
}

int auv_weight_filters(const AuvFrequencyWeights *w, AuvFilter *f1, AuvFilter *f3, char *why)
{
    if (auv_weights_validate(w, why)) return 1;
    *f1 = lead_lag(w->fw_k1, w->fw_a1, w->fw_b1);
    AuvFilter f2_inv = lead_lag(1.0 / w->fw_k2, w->fw_b2, w->fw_a2);
    *f3 = series(f1, &f2_inv);
    return 0;
}

void auv_augmented_model(const AuvModel *model, const AuvFilter *f1, const AuvFilter *f3, AuvModel *out)
{
    int n3 = f3->n, n = model->n, n1 = f1->n, nb = n3 + n + n1;
    memset(out, 0, sizeof *out);
    out->n = nb;
    out->u0 = model->u0;
    for (int i = 0; i < n3; i++)
        for (int j = 0; j < n3; j++) out->A[IDX(nb, i, j)] = f3->A[IDX(n3, i, j)];
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n3; j++) out->A[IDX(nb, n3 + i, j)] = model->B[i] * f3->C[j];
        for (int j = 0; j < n; j++) out->A[IDX(nb, n3 + i, n3 + j)] = model->A[IDX(n, i, j)];
        for (int j = 0; j < n1; j++) out->A[IDX(nb, n3 + i, n3 + n + j)] = model->G[i] * f1->C[j];
    }
    for (int i = 0; i < n1; i++)
        for (int j = 0; j < n1; j++) out->A[IDX(nb, n3 + n + i, n3 + n + j)] = f1->A[IDX(n1, i, j)];
    for (int i = 0; i < n3; i++) out->B[i] = f3->B[i];
    for (int i = 0; i < n; i++) out->B[n3 + i] = model->B[i] * f3->D;
    for (int i = 0; i < n; i++) out->G[n3 + i] = model->G[i] * f1->D;
    for (int i = 0; i < n1; i++) out->G[n3 + n + i] = f1->B[i];
    for (int i = 0; i < n; i++) out->C[n3 + i] = model->C[i];
}

/* zoh_input_matrix: Gamma = int_0^h e^{A s} ds B, the last column of e^{[[A, B], [0, 0]] h}. */
static int zoh_input(int n, const double *A, const double *B, double h, double *gamma, LaWorkspace *ws)
{
    double big[(AUV_MAX_STATES + 1) * (AUV_MAX_STATES + 1)], e[(AUV_MAX_STATES + 1) * (AUV_MAX_STATES + 1)];
    int nb = n + 1;
    memset(big, 0, sizeof big);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) big[IDX(nb, i, j)] = A[IDX(n, i, j)] * h;
        big[IDX(nb, i, n)] = B[i] * h;
    }
    int status = la_expm(nb, big, e, ws);
    if (status != LA_OK) return status;
    for (int i = 0; i < n; i++) gamma[i] = e[IDX(nb, i, n)];
    return LA_OK;
}

int auv_sampled_filter(const AuvModel *model, const double *Q_o, double R_o, const AuvFilter *f3,
                       const double *bias, double h, AuvSampledFilter *out, LaWorkspace *ws, char *why)
{
    if (!(isfinite(h) && h > 0.0)) return refuse(why, "communication step %s=%.17g must be > 0 s", "h", h);
    int n = model->n, N = 2 * n;
    const double *A = model->A, *C = model->C;
    memset(out, 0, sizeof *out);
    out->h = h;
    out->n = n;
    /* van_loan_discretisation: e^{[[-A, Q], [0, A^T]] h} = [[., Phi^-1 Q_d], [0, Phi^T]] */
    double big[4 * AUV_MAX_STATES * AUV_MAX_STATES], e[4 * AUV_MAX_STATES * AUV_MAX_STATES];
    memset(big, 0, sizeof big);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            big[IDX(N, i, j)] = -A[IDX(n, i, j)] * h;
            big[IDX(N, i, n + j)] = Q_o[IDX(n, i, j)] * h;
            big[IDX(N, n + i, n + j)] = A[IDX(n, j, i)] * h;
        }
    int status = la_expm(N, big, e, ws);
    if (status == LA_OK) {
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) out->Phi[IDX(n, i, j)] = e[IDX(N, n + j, n + i)];
        double q[AUV_MAX_STATES * AUV_MAX_STATES];
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double acc = 0.0;
                for (int k = 0; k < n; k++) acc += out->Phi[IDX(n, i, k)] * e[IDX(N, k, n + j)];
                q[IDX(n, i, j)] = acc;
            }
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) out->Q_d[IDX(n, i, j)] = 0.5 * (q[IDX(n, i, j)] + q[IDX(n, j, i)]);
        status = zoh_input(n, A, model->B, h, out->Gamma, ws);
        if (status == LA_OK && bias) status = zoh_input(n, A, bias, h, out->Gamma_b, ws);
    }
    if (status != LA_OK) {
        snprintf(why, AUV_WHY, "sampled filter at h=%.17g s: matrix exponential failed (%s)", h, la_status_text(status));
        return 1;
    }
    out->R_d = R_o / h;
    /* P_prior of the DARE of (Phi^T, C^T, Q_d, R_d): the filter's steady-state prediction covariance */
    double phi_t[AUV_MAX_STATES * AUV_MAX_STATES];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) phi_t[IDX(n, i, j)] = out->Phi[IDX(n, j, i)];
    status = la_dare(n, 1, phi_t, C, out->Q_d, &out->R_d, out->P_prior, ws);
    if (status != LA_OK) {
        snprintf(why, AUV_WHY, "sampled filter at h=%.17g s: the discrete Riccati equation has no stabilising "
                 "solution (%s)", h, la_status_text(status));
        return 1;
    }
    double pc[AUV_MAX_STATES], cpc = 0.0;
    for (int i = 0; i < n; i++) {
        double acc = 0.0;
        for (int j = 0; j < n; j++) acc += out->P_prior[IDX(n, i, j)] * C[j];
        pc[i] = acc;
    }
    for (int i = 0; i < n; i++) cpc += C[i] * pc[i];
    out->S = cpc + out->R_d;
    for (int i = 0; i < n; i++) out->L[i] = pc[i] / out->S;
    if (f3 && f3->n > 0) {
        double a3h[4];
        int n3 = f3->n;
        out->n3 = n3;
        for (int i = 0; i < n3 * n3; i++) a3h[i] = f3->A[i] * h;
        status = la_expm(n3, a3h, out->Phi3, ws);
        if (status == LA_OK) status = zoh_input(n3, f3->A, f3->B, h, out->Gamma3, ws);
        if (status != LA_OK) {
            snprintf(why, AUV_WHY, "series filter F3 at h=%.17g s: matrix exponential failed (%s)", h,
                     la_status_text(status));
            return 1;
        }
    }
    return 0;
}

void auv_filter_cache_clear(AuvFilterCache *cache) { memset(cache, 0, sizeof *cache); }

static int same_model(const AuvModel *a, const AuvModel *b)
{
    int n = a->n;
    if (n != b->n || a->u0 != b->u0) return 0;
    for (int i = 0; i < n * n; i++)
        if (a->A[i] != b->A[i]) return 0;
    for (int i = 0; i < n; i++)
        if (a->B[i] != b->B[i] || a->G[i] != b->G[i] || a->C[i] != b->C[i]) return 0;
    return 1;
}

static int same_filter(const AuvFilter *a, const AuvFilter *b)
{
    if (a->n != b->n || a->D != b->D) return 0;
    for (int i = 0; i < a->n * a->n; i++)
        if (a->A[i] != b->A[i]) return 0;
    for (int i = 0; i < a->n; i++)
        if (a->B[i] != b->B[i] || a->C[i] != b->C[i]) return 0;
    return 1;
}

/* Empty the cache unless it was made for this design; then remember the design. */
static void key_cache(AuvFilterCache *cache, const AuvModel *model, const double *Q_o, double R_o, const AuvFilter *f3,
                      const double *bias)
{
    AuvFilter none;
    memset(&none, 0, sizeof none);
    if (!f3) f3 = &none;
    int n = model->n;
    int same = cache->keyed && same_model(&cache->key_model, model) && cache->key_R_o == R_o &&
               same_filter(&cache->key_f3, f3);
    for (int i = 0; same && i < n * n; i++) same = cache->key_Q_o[i] == Q_o[i];
    if (same) same = cache->key_has_bias == (bias != NULL);
    for (int i = 0; same && bias && i < n; i++) same = cache->key_bias[i] == bias[i];
    if (same) return;
    memset(cache, 0, sizeof *cache);
    cache->keyed = 1;
    cache->key_model = *model;
    memcpy(cache->key_Q_o, Q_o, (size_t)(n * n) * sizeof(double));
    cache->key_R_o = R_o;
    cache->key_f3 = *f3;
    cache->key_has_bias = bias != NULL;
    if (bias) memcpy(cache->key_bias, bias, (size_t)n * sizeof(double));
}

const AuvSampledFilter *auv_filter_for(AuvFilterCache *cache, const AuvModel *model, const double *Q_o, double R_o,
                                       const AuvFilter *f3, const double *bias, double h, LaWorkspace *ws,
                                       char *why)
{
    key_cache(cache, model, Q_o, R_o, f3, bias);
    for (int i = 0; i < cache->count; i++)
        if (cache->entry[i].h == h) {
            cache->last_used[i] = ++cache->clock;
            return &cache->entry[i];
        }
    int slot = cache->count;
    if (slot == AUV_FILTER_CACHE) { /* full: replace the least recently used */
        slot = 0;
        for (int i = 1; i < AUV_FILTER_CACHE; i++)
            if (cache->last_used[i] < cache->last_used[slot]) slot = i;
    }
    if (auv_sampled_filter(model, Q_o, R_o, f3, bias, h, &cache->entry[slot], ws, why)) {
        /* nothing half-designed stays in the cache */
        if (slot < cache->count) {
            cache->entry[slot] = cache->entry[cache->count - 1];
            cache->last_used[slot] = cache->last_used[cache->count - 1];
            cache->count--;
        }
        return NULL;
    }
    if (slot == cache->count) cache->count++;
    cache->last_used[slot] = ++cache->clock;
    return &cache->entry[slot];
}

int auv_model_valid(const AuvModel *model)
{
    int n = model->n;
    if (n < 1 || n > AUV_MAX_STATES || !isfinite(model->u0)) return 0;
    for (int i = 0; i < n * n; i++)
        if (!isfinite(model->A[i])) return 0;
    for (int i = 0; i < n; i++)
        if (!isfinite(model->B[i]) || !isfinite(model->G[i]) || !isfinite(model->C[i])) return 0;
    return 1;
}
