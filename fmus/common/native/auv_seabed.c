/*
 * auv_seabed.c: the seabed profiles and the CSV floor of auv_cosim/seabed.py in C (auv_seabed.h).
 */
#if !defined(_WIN32) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 200809L /* stat(): os.path.isfile */
#endif

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>

#include "auv_seabed.h"
#include "auv_text.h"

#define PI 3.141592653589793

/* ---- the analytic profiles ------------------------------------------------------------------------- */

static int refuse(char *why, const char *name, double value, const char *rule)
{
    char r[AUV_REPR_DOUBLE];
    snprintf(why, AUV_SEABED_WHY, "seabed parameter %s=%s %s", name, auv_repr_double(value, r), rule);
    return 1;
}

/* _check_slope */
static int check_slope(const char *name, double value, char *why)
{
    if (isfinite(value) && fabs(value) < 0.5 * PI) return 0;
    return refuse(why, name, value, "must be a slope angle in (-pi/2, pi/2) rad");
}

static int make_random(const AuvSeabedParams *q, AuvProfile *p, char *why)
{
    if (!(isfinite(q->rms) && q->rms >= 0.0)) return refuse(why, "rms", q->rms, "must be >= 0 m");
    if (!(isfinite(q->wavelength) && q->wavelength > 0.0))
        return refuse(why, "wavelength", q->wavelength, "must be > 0 m");
    if (check_slope("mean_slope", q->mean_slope, why)) return 1;
    /* RandomRoughFloor.__post_init__: default_rng(seed); k in equal sub-bands of [k_max / band, k_max]
     * (np.linspace: i * step + start, the last edge = stop), then the phases */
    AuvPcg64 rng;
    auv_pcg64_seed(&rng, (uint64_t)q->seed);
    const int n = AUV_ROUGH_COMPONENTS;
    double k_max = 2.0 * PI / q->wavelength;
    double k_min = k_max / AUV_ROUGH_BAND;
    double step = (k_max - k_min) / (double)n;
    double edges[AUV_ROUGH_COMPONENTS + 1];
    for (int i = 0; i < n; i++) edges[i] = (double)i * step + k_min;
    edges[n] = k_max;
    for (int i = 0; i < n; i++) p->k_i[i] = edges[i] + (edges[i + 1] - edges[i]) * auv_random_double(&rng);
    for (int i = 0; i < n; i++) p->phi[i] = (2.0 * PI) * auv_random_double(&rng);
    double a = q->rms * sqrt(2.0 / (double)n);
    double bound = 0.0;
    for (int i = 0; i < n; i++) {
        p->a[i] = a;
        bound += fabs(a) * p->k_i[i] * p->k_i[i];
    }
    p->t = tan(q->mean_slope);
    p->z0 = q->z0;
    p->curvature_bound = bound;
    return 0;
}

int auv_make_profile(const AuvSeabedParams *q, AuvProfile *p, AuvSpline *spline, int read_file, char *why)
{
    static const char *const names[AUV_SEABED_KINDS] = {"line", "parabola", "sinusoid", "csv", "random"};
    memset(p, 0, sizeof *p);
    p->kind = -1;
    for (int k = 0; k < AUV_SEABED_KINDS; k++)
        if (strcmp(q->kind, names[k]) == 0) p->kind = k;
    p->z0 = q->z0;
    switch (p->kind) {
    case AUV_SEABED_LINE:
        if (check_slope("slope", q->slope, why)) return 1;
        p->t = tan(q->slope);
        p->curvature_bound = 0.0;
        return 0;
    case AUV_SEABED_PARABOLA:
        if (!isfinite(q->curvature)) return refuse(why, "curvature", q->curvature, "must be finite");
        if (!(isfinite(q->length_scale) && q->length_scale > 0.0))
            return refuse(why, "length_scale", q->length_scale, "must be > 0 m");
        p->curvature = q->curvature;
        p->length_scale = q->length_scale;
        p->curvature_bound = fabs(2.0 * q->curvature / q->length_scale);
        return 0;
    case AUV_SEABED_SINUSOID:
        if (!(isfinite(q->period) && q->period > 0.0)) return refuse(why, "period", q->period, "must be > 0");
        if (!(isfinite(q->u0) && q->u0 > 0.0)) return refuse(why, "u0", q->u0, "must be > 0");
        if (!isfinite(q->amplitude)) return refuse(why, "amplitude", q->amplitude, "must be finite");
        if (check_slope("mean_slope", q->mean_slope, why)) return 1;
        p->period = q->period;
        p->u0 = q->u0;
        p->amplitude = q->amplitude;
        p->k = 2.0 * PI / (q->period * q->u0);
        p->t = tan(q->mean_slope);
        p->curvature_bound = fabs(q->amplitude) * pow(p->k, 2.0);
        return 0;
    case AUV_SEABED_CSV:
        if (!spline) {
            snprintf(why, AUV_SEABED_WHY, "seabed kind 'csv' needs the spline table");
            return 1;
        }
        if (read_file) {
            if (auv_read_floor_csv(q->csv_path, spline, why)) return 1;
        } else if (!spline->loaded || strcmp(spline->path, q->csv_path) != 0) {
            snprintf(why, AUV_SEABED_WHY, "the floor file is read at exitInitializationMode");
            return 1;
        }
        p->curvature_bound = spline->curvature_bound;
        return 0;
    case AUV_SEABED_RANDOM:
        return make_random(q, p, why);
    default: {
        char r[300];
        auv_repr_string(q->kind, strlen(q->kind), r, sizeof r);
        snprintf(why, AUV_SEABED_WHY, "seabed kind %s is not one of line, parabola, sinusoid, csv, random", r);
        return 1;
    }
    }
}

int auv_profile_valid(const AuvProfile *p)
{
    if (p->kind < 0 || p->kind >= AUV_SEABED_KINDS) return 0;
    double scalars[] = {p->z0, p->t, p->curvature, p->length_scale, p->period, p->u0, p->amplitude, p->k,
                        p->curvature_bound};
    for (size_t i = 0; i < sizeof scalars / sizeof scalars[0]; i++)
        if (!isfinite(scalars[i])) return 0;
    if (p->kind == AUV_SEABED_PARABOLA && !(p->length_scale > 0.0)) return 0;
    for (int i = 0; i < AUV_ROUGH_COMPONENTS; i++)
        if (!isfinite(p->a[i]) || !isfinite(p->k_i[i]) || !isfinite(p->phi[i])) return 0;
    return p->curvature_bound >= 0.0;
}

/* bisect.bisect_right(x[0:n], value) */
static long bisect_right(const double *x, long n, double value)
{
    long lo = 0, hi = n;
    while (lo < hi) {
        long mid = (lo + hi) / 2;
        if (value < x[mid]) hi = mid;
        else lo = mid + 1;
    }
    return lo;
}

void auv_profile_eval(const AuvProfile *p, const AuvSpline *s, double x, double out[3])
{
    switch (p->kind) {
    case AUV_SEABED_LINE: /* InclinedLine.z_dz_d2z */
        out[0] = p->z0 - p->t * x;
        out[1] = -p->t;
        out[2] = 0.0;
        return;
    case AUV_SEABED_PARABOLA: {
        double c = p->curvature, length = p->length_scale;
        out[0] = p->z0 - c * x * x / length;
        out[1] = -2.0 * c * x / length;
        out[2] = -2.0 * c / length;
        return;
    }
    case AUV_SEABED_SINUSOID: {
        double k = p->k, t = p->t;
        double a_sin = p->amplitude * sin(k * x);
        out[0] = p->z0 - t * x - a_sin;
        out[1] = -t - p->amplitude * k * cos(k * x);
        out[2] = k * k * a_sin;
        return;
    }
    case AUV_SEABED_RANDOM: {
        double t = p->t;
        double z = p->z0 - t * x, dz = -t, d2z = 0.0;
        for (int i = 0; i < AUV_ROUGH_COMPONENTS; i++) {
            double a = p->a[i], k = p->k_i[i];
            double arg = k * x + p->phi[i];
            double sv = a * sin(arg), cv = a * cos(arg);
            z += sv;
            dz += k * cv;
            d2z -= k * k * sv;
        }
        out[0] = z, out[1] = dz, out[2] = d2z;
        return;
    }
    case AUV_SEABED_CSV: {
        const double *e = s->ends;
        if (x <= e[0]) {
            out[0] = e[1] + e[2] * (x - e[0]), out[1] = e[2], out[2] = 0.0;
            return;
        }
        if (x >= e[3]) {
            out[0] = e[4] + e[5] * (x - e[3]), out[1] = e[5], out[2] = 0.0;
            return;
        }
        long i = bisect_right(s->x, s->n, x) - 1;
        if (i > s->n - 2) i = s->n - 2; /* only for x = NaN (Python: an IndexError) */
        if (i < 0) i = 0;
        double c3 = s->c3[i], c2 = s->c2[i], c1 = s->c1[i], c0 = s->c0[i];
        double t = x - s->x[i];
        out[0] = ((c3 * t + c2) * t + c1) * t + c0;
        out[1] = (3.0 * c3 * t + 2.0 * c2) * t + c1;
        out[2] = 6.0 * c3 * t + 2.0 * c2;
        return;
    }
    default:
        out[0] = out[1] = out[2] = NAN;
    }
}

double auv_profile_z(const AuvProfile *p, const AuvSpline *s, double x)
{
    switch (p->kind) {
    case AUV_SEABED_LINE: return p->z0 - p->t * x;
    case AUV_SEABED_PARABOLA: return p->z0 - p->curvature * x * x / p->length_scale;
    case AUV_SEABED_SINUSOID: return p->z0 - p->t * x - p->amplitude * sin(p->k * x);
    default: {
        double out[3];
        auv_profile_eval(p, s, x, out);
        return out[0];
    }
    }
}

double auv_line_closest(const AuvProfile *p, double x_c, double z_c)
{
    double t = p->t;
    return (x_c + t * (p->z0 - z_c)) / (1.0 + t * t);
}

/* ---- the spline: CubicSpline(x, z, bc_type="natural") ---------------------------------------------- */

static void build_spline(AuvSpline *s)
{
    long n = s->n;
    const double *x = s->x, *y = s->z;
    /* work arrays: d (diagonal) in c3, du (upper) in c2, dl (lower) in c1, b then the slopes in c0 */
    double *d = s->c3, *du = s->c2, *dl = s->c1, *b = s->c0;
    double dx0 = x[1] - x[0], dxl = x[n - 1] - x[n - 2];
    /* A[1, 1:-1] = 2 (dx[:-1] + dx[1:]), A[0, 2:] = dx[:-1], A[-1, :-2] = dx[1:],
     * b[1:-1] = 3 (dx[1:] slope[:-1] + dx[:-1] slope[1:]) */
    d[0] = 2.0 * dx0;
    du[0] = dx0;
    for (long i = 1; i < n - 1; i++) {
        double dx_prev = x[i] - x[i - 1], dx_next = x[i + 1] - x[i];
        double slope_prev = (y[i] - y[i - 1]) / dx_prev, slope_next = (y[i + 1] - y[i]) / dx_next;
        d[i] = 2.0 * (dx_prev + dx_next);
        b[i] = 3.0 * (dx_next * slope_prev + dx_prev * slope_next);
        du[i] = dx_prev;     /* du[j] = A[0, j + 1] = dx[j - 1] */
        dl[i - 1] = dx_next; /* dl[j] = A[2, j] = dx[j + 1] */
    }
    dl[n - 2] = dxl; /* A[-1, -2] = dx[-1] */
    d[n - 1] = 2.0 * dxl;
    b[0] = -0.5 * 0.0 * (dx0 * dx0) + 3.0 * (y[1] - y[0]);            /* z''(x0) = 0 */
    b[n - 1] = 0.5 * 0.0 * (dxl * dxl) + 3.0 * (y[n - 1] - y[n - 2]); /* z''(xn) = 0 */
    /* LAPACK dgtsv (one right-hand side): elimination with partial pivoting, then back substitution;
     * dl holds the second superdiagonal of U after an interchange. */
    for (long i = 0; i < n - 2; i++) {
        if (fabs(d[i]) >= fabs(dl[i])) {
            double fact = dl[i] / d[i];
            d[i + 1] = d[i + 1] - fact * du[i];
            b[i + 1] = b[i + 1] - fact * b[i];
            dl[i] = 0.0;
        } else {
            double fact = d[i] / dl[i];
            d[i] = dl[i];
            double temp = d[i + 1];
            d[i + 1] = du[i] - fact * temp;
            dl[i] = du[i + 1];
            du[i + 1] = -fact * dl[i];
            du[i] = temp;
            temp = b[i];
            b[i] = b[i + 1];
            b[i + 1] = temp - fact * b[i + 1];
        }
    }
    {
        long i = n - 2;
        if (fabs(d[i]) >= fabs(dl[i])) {
            double fact = dl[i] / d[i];
            d[i + 1] = d[i + 1] - fact * du[i];
            b[i + 1] = b[i + 1] - fact * b[i];
        } else {
            double fact = d[i] / dl[i];
            d[i] = dl[i];
            double temp = d[i + 1];
            d[i + 1] = du[i] - fact * temp;
            du[i] = temp;
            temp = b[i];
            b[i] = b[i + 1];
            b[i + 1] = temp - fact * b[i + 1];
        }
    }
    b[n - 1] = b[n - 1] / d[n - 1];
    b[n - 2] = (b[n - 2] - du[n - 2] * b[n - 1]) / d[n - 2];
    for (long i = n - 3; i >= 0; i--) b[i] = (b[i] - du[i] * b[i + 1] - dl[i] * b[i + 2]) / d[i];
    /* CubicHermiteSpline: t = (s_i + s_i+1 - 2 slope_i) / dx_i; c = (t / dx, (slope - s_i) / dx - t, s_i, y_i).
     * In place: at interval i the slopes s_i, s_i+1 are read before c0[i] = y_i overwrites s_i. */
    const double *sl = b;
    for (long i = 0; i < n - 1; i++) {
        double dx = x[i + 1] - x[i];
        double slope = (y[i + 1] - y[i]) / dx;
        double s_i = sl[i], s_next = sl[i + 1];
        double t = (s_i + s_next - 2.0 * slope) / dx;
        s->c3[i] = t / dx;
        s->c2[i] = (slope - s_i) / dx - t;
        s->c1[i] = s_i;
        s->c0[i] = y[i];
    }
    /* the end slopes as PPoly evaluates the first derivative (evaluate_poly1, nu = 1) */
    double dz0 = 0.0 + s->c1[0] * 1.0 * 1.0;
    dz0 = dz0 + s->c2[0] * 0.0 * 2.0;
    dz0 = dz0 + s->c3[0] * (0.0 * 0.0) * 3.0;
    long last = n - 2;
    double tl = x[n - 1] - x[last];
    double dzn = 0.0 + s->c1[last] * 1.0 * 1.0;
    double zpow = tl;
    dzn = dzn + s->c2[last] * zpow * 2.0;
    zpow = zpow * tl;
    dzn = dzn + s->c3[last] * zpow * 3.0;
    s->ends[0] = x[0], s->ends[1] = y[0], s->ends[2] = dz0;
    s->ends[3] = x[n - 1], s->ends[4] = y[n - 1], s->ends[5] = dzn;
    /* curvature_bound: z'' is linear on each piece, so its extremes are at the knots */
    double bound = 0.0;
    int first = 1;
    for (long i = 0; i < n - 1; i++) {
        double at_a = fabs(2.0 * s->c2[i]), at_b = fabs(6.0 * s->c3[i] * (x[i + 1] - x[i]) + 2.0 * s->c2[i]);
        double piece = at_b > at_a ? at_b : at_a; /* max(a, b): the first of equals */
        if (first || piece > bound) bound = piece;
        first = 0;
    }
    s->curvature_bound = bound;
}

/* ---- read_floor_csv ------------------------------------------------------------------------------- */

#define FIELD_LIMIT 131072L    /* csv.field_size_limit() */



static void put_utf8(AuvCsvReader *r, int slot, uint32_t cp)
{
    unsigned char b[4];
    int n;
    if (cp < 0x80) b[0] = (unsigned char)cp, n = 1;
    else if (cp < 0x800) b[0] = (unsigned char)(0xC0 | (cp >> 6)), b[1] = (unsigned char)(0x80 | (cp & 0x3F)), n = 2;
    else if (cp < 0x10000)
        b[0] = (unsigned char)(0xE0 | (cp >> 12)), b[1] = (unsigned char)(0x80 | ((cp >> 6) & 0x3F)),
        b[2] = (unsigned char)(0x80 | (cp & 0x3F)), n = 3;
    else
        b[0] = (unsigned char)(0xF0 | (cp >> 18)), b[1] = (unsigned char)(0x80 | ((cp >> 12) & 0x3F)),
        b[2] = (unsigned char)(0x80 | ((cp >> 6) & 0x3F)), b[3] = (unsigned char)(0x80 | (cp & 0x3F)), n = 4;
    if (r->cell_len[slot] + (size_t)n > AUV_CSV_CELL) {
        r->cell_overflow[slot] = 1;
        return;
    }
    memcpy(r->cell[slot] + r->cell_len[slot], b, (size_t)n);
    r->cell_len[slot] += (size_t)n;
}

/* parse_add_char */
static void add_char(AuvCsvReader *r, uint32_t cp)
{
    if (r->field_len >= FIELD_LIMIT) {
        r->csv_error = 1;
        return;
    }
    r->field_len++;
    if (!auv_is_space(cp)) r->any_text = 1;
    if (r->field_count < 2) put_utf8(r, r->field_count, cp);
}

/* parse_save_field */
static void save_field(AuvCsvReader *r)
{
    r->field_count++;
    r->field_len = 0;
    if (r->field_count < 2) {
        r->cell_len[r->field_count] = 0;
        r->cell_overflow[r->field_count] = 0;
    }
}

static void start_row(AuvCsvReader *r)
{
    r->field_count = 0;
    r->any_text = 0;
    r->field_len = 0;
    r->cell_len[0] = r->cell_len[1] = 0;
    r->cell_overflow[0] = r->cell_overflow[1] = 0;
}

/* str.strip() of a cell: its first and last non-space code points */
static void strip(const char *s, size_t len, size_t *begin, size_t *end)
{
    size_t b = 0, e = len;
    while (b < e) {
        uint32_t cp = 0;
        size_t n = 1;
        unsigned c = (unsigned char)s[b];
        if (c >= 0xC0) {
            n = c >= 0xF0 ? 4 : c >= 0xE0 ? 3 : 2;
            if (b + n > e) break;
            cp = c & (0x3Fu >> (n - 1));
            for (size_t i = 1; i < n; i++) cp = (cp << 6) | ((unsigned char)s[b + i] & 0x3Fu);
        } else {
            cp = c;
        }
        if (!auv_is_space(cp)) break;
        b += n;
    }
    while (e > b) {
        size_t start = e - 1;
        while (start > b && ((unsigned char)s[start] & 0xC0) == 0x80) start--;
        uint32_t cp = (unsigned char)s[start];
        size_t n = e - start;
        if (n > 1) {
            cp &= 0x3Fu >> (n - 1);
            for (size_t i = 1; i < n; i++) cp = (cp << 6) | ((unsigned char)s[start + i] & 0x3Fu);
        }
        if (!auv_is_space(cp)) break;
        e = start;
    }
    *begin = b;
    *end = e;
}

static void row_fail(AuvCsvReader *r, const char *format, const char *a, const char *b)
{
    if (r->row_error) return;
    r->row_error = 1;
    char detail[600];
    snprintf(detail, sizeof detail, format, a, b);
    snprintf(r->row_message, sizeof r->row_message, "seabed csv file %s line %ld: %s", r->path_repr, r->row, detail);
}

/* One row of csv.reader, through read_floor_csv's loop. */
static void end_row(AuvCsvReader *r)
{
    r->row++;
    if (r->row_error) return; /* the loop stopped at its first error; only reading errors can still come */
    size_t b0 = 0, e0 = 0, b1 = 0, e1 = 0;
    if (r->field_count >= 1) strip(r->cell[0], r->cell_len[0], &b0, &e0);
    if (!r->any_text || (r->field_count >= 1 && e0 > b0 && r->cell[0][b0] == '#')) return;
    int first = !r->seen_row;
    r->seen_row = 1;
    if (r->field_count != 2) {
        char count[24];
        snprintf(count, sizeof count, "%d", r->field_count);
        row_fail(r, "expected 2 columns x,z, got %s%s", count, "");
        return;
    }
    strip(r->cell[1], r->cell_len[1], &b1, &e1);
    double x = 0.0, z = 0.0;
    int ok = !r->cell_overflow[0] && !r->cell_overflow[1] && auv_parse_float(r->cell[0] + b0, e0 - b0, &x) &&
             auv_parse_float(r->cell[1] + b1, e1 - b1, &z);
    if (!ok) {
        if (first) return; /* header row */
        char joined[2 * AUV_CSV_CELL + 2], text[256];
        memcpy(joined, r->cell[0] + b0, e0 - b0);
        joined[e0 - b0] = ',';
        memcpy(joined + (e0 - b0) + 1, r->cell[1] + b1, e1 - b1);
        auv_repr_string(joined, (e0 - b0) + 1 + (e1 - b1), text, sizeof text);
        row_fail(r, "%s is not two numbers%s", text, "");
        return;
    }
    char rx[AUV_REPR_DOUBLE], rz[AUV_REPR_DOUBLE];
    if (!(isfinite(x) && isfinite(z))) {
        char text[2 * AUV_REPR_DOUBLE + 8];
        snprintf(text, sizeof text, "x=%s, z=%s", auv_repr_double(x, rx), auv_repr_double(z, rz));
        row_fail(r, "%s must be finite%s", text, "");
        return;
    }
    if (r->points > 0 && x <= r->last_x) {
        char text[2 * AUV_REPR_DOUBLE + 64];
        snprintf(text, sizeof text, "x=%s is not greater than the previous x=%s", auv_repr_double(x, rx),
                 auv_repr_double(r->last_x, rz));
        row_fail(r, "%s (x must be strictly increasing)%s", text, "");
        return;
    }
    if (r->points < AUV_SPLINE_CAPACITY) {
        r->s->x[r->points] = x;
        r->s->z[r->points] = z;
    } else {
        r->over_capacity = 1;
    }
    r->points++;
    r->last_x = x;
}

#define EOL 0xFFFFFFFFu

/* parse_process_char of CPython's _csv.c for the excel dialect (delimiter ',', quote '"', doubled
 * quotes, no escape character, strict off); EOL ends a line. */
static void process(AuvCsvReader *r, uint32_t c)
{
    switch (r->state) {
    case AUV_CSV_START_RECORD:
        if (c == EOL) return; /* (not reached: every line has a character) */
        if (c == '\n' || c == '\r') {
            r->state = AUV_CSV_EAT_CRNL;
            return;
        }
        r->state = AUV_CSV_START_FIELD;
        /* fall through */
    case AUV_CSV_START_FIELD:
        if (c == '\n' || c == '\r' || c == EOL) {
            save_field(r);
            r->state = c == EOL ? AUV_CSV_START_RECORD : AUV_CSV_EAT_CRNL;
        } else if (c == '"') {
            r->state = AUV_CSV_IN_QUOTED_FIELD;
        } else if (c == ',') {
            save_field(r);
        } else {
            add_char(r, c);
            r->state = AUV_CSV_IN_FIELD;
        }
        return;
    case AUV_CSV_IN_FIELD:
        if (c == '\n' || c == '\r' || c == EOL) {
            save_field(r);
            r->state = c == EOL ? AUV_CSV_START_RECORD : AUV_CSV_EAT_CRNL;
        } else if (c == ',') {
            save_field(r);
            r->state = AUV_CSV_START_FIELD;
        } else {
            add_char(r, c);
        }
        return;
    case AUV_CSV_IN_QUOTED_FIELD:
        if (c == EOL) return;
        if (c == '"') r->state = AUV_CSV_QUOTE_IN_QUOTED_FIELD;
        else add_char(r, c);
        return;
    case AUV_CSV_QUOTE_IN_QUOTED_FIELD:
        if (c == '"') {
            add_char(r, c);
            r->state = AUV_CSV_IN_QUOTED_FIELD;
        } else if (c == ',') {
            save_field(r);
            r->state = AUV_CSV_START_FIELD;
        } else if (c == '\n' || c == '\r' || c == EOL) {
            save_field(r);
            r->state = c == EOL ? AUV_CSV_START_RECORD : AUV_CSV_EAT_CRNL;
        } else {
            add_char(r, c);
            r->state = AUV_CSV_IN_FIELD;
        }
        return;
    case AUV_CSV_EAT_CRNL:
        if (c == EOL) r->state = AUV_CSV_START_RECORD;
        /* '\n', '\r': nothing; another character cannot follow within a line (lines end at them) */
        return;
    }
}

/* The end of a line: EOL to the parser, a finished row to the loop; 1 when the reader raised. */
static int end_line(AuvCsvReader *r)
{
    process(r, EOL);
    if (r->csv_error) {
        snprintf(r->why, AUV_SEABED_WHY, "seabed csv file %s cannot be read: field larger than field limit (%ld)",
                 r->path_repr, FIELD_LIMIT);
        return 1;
    }
    if (r->state == AUV_CSV_START_RECORD) {
        end_row(r);
        start_row(r);
    }
    return 0;
}

static int is_regular_file(const char *path)
{
#ifdef _WIN32
    struct _stat st;
    return _stat(path, &st) == 0 && (st.st_mode & _S_IFMT) == _S_IFREG;
#else
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
#endif
}

static int decode_error(AuvCsvReader *r, const unsigned char *data, size_t start, size_t end, const char *reason)
{
    if (end == start + 1)
        snprintf(r->why, AUV_SEABED_WHY,
                 "seabed csv file %s cannot be read: 'utf-8' codec can't decode byte 0x%02x in position %lu: %s",
                 r->path_repr, data[start], (unsigned long)start, reason);
    else
        snprintf(r->why, AUV_SEABED_WHY,
                 "seabed csv file %s cannot be read: 'utf-8' codec can't decode bytes in position %lu-%lu: %s",
                 r->path_repr, (unsigned long)start, (unsigned long)(end - 1), reason);
    return 1;
}

#define CONT(b) (((b) & 0xC0) == 0x80)

/* Python's UTF-8 decoder over one chunk (with the incomplete tail of the last one in front): the code
 * points into cps, the incomplete tail of this one (if not final) back into pending.  1: a decoding
 * error (the message in why). */
static int decode_chunk(AuvCsvReader *r, const unsigned char *data, size_t len, int final, uint32_t *cps, size_t *n_cps,
                        unsigned char *pending, size_t *n_pending)
{
    size_t i = 0, n = 0;
    *n_pending = 0;
    while (i < len) {
        unsigned c = data[i];
        size_t left = len - i;
        if (c < 0x80) {
            cps[n++] = c;
            i++;
            continue;
        }
        if (c < 0xC2) return decode_error(r, data, i, i + 1, "invalid start byte");
        int need = c < 0xE0 ? 2 : c < 0xF0 ? 3 : c < 0xF5 ? 4 : 0;
        if (need == 0) return decode_error(r, data, i, i + 1, "invalid start byte");
        /* the second byte's range depends on the first (no overlong forms, no surrogates, <= U+10FFFF) */
        unsigned lo = 0x80, hi = 0xBF;
        if (c == 0xE0) lo = 0xA0;
        if (c == 0xED) hi = 0x9F;
        if (c == 0xF0) lo = 0x90;
        if (c == 0xF4) hi = 0x8F;
        if (left >= 2 && (!CONT(data[i + 1]) || data[i + 1] < lo || data[i + 1] > hi))
            return decode_error(r, data, i, i + 1, "invalid continuation byte");
        if (need >= 3 && left >= 3 && !CONT(data[i + 2]))
            return decode_error(r, data, i, i + 2, "invalid continuation byte");
        if (need == 4 && left >= 4 && !CONT(data[i + 3]))
            return decode_error(r, data, i, i + 3, "invalid continuation byte");
        if (left < (size_t)need) {
            if (final) return decode_error(r, data, i, len, "unexpected end of data");
            memcpy(pending, data + i, left);
            *n_pending = left;
            break;
        }
        uint32_t cp = c & (0x7Fu >> need);
        for (int k = 1; k < need; k++) cp = (cp << 6) | (data[i + (size_t)k] & 0x3Fu);
        cps[n++] = cp;
        i += (size_t)need;
    }
    *n_cps = n;
    return 0;
}



static int read_file(AuvCsvReader *r, FILE *f)
{
    unsigned char pending[4];
    size_t n_pending = 0;
    int cr = 0; /* the last character was '\r': the line ends unless '\n' follows */
    int line_open = 0;
    for (;;) {
        memcpy(r->data, pending, n_pending);
        size_t got = fread(r->data + n_pending, 1, AUV_CSV_CHUNK, f);
        if (got < AUV_CSV_CHUNK && ferror(f)) {
            snprintf(r->why, AUV_SEABED_WHY, "seabed csv file %s cannot be read: [Errno %d] %s", r->path_repr, errno,
                     strerror(errno));
            return 1;
        }
        int final = got == 0;
        size_t n_cps = 0, len = n_pending + got;
        if (decode_chunk(r, r->data, len, final, r->cps, &n_cps, pending, &n_pending)) return 1;
        for (size_t i = 0; i < n_cps; i++) {
            uint32_t c = r->cps[i];
            if (cr) {
                cr = 0;
                if (c == '\n') {
                    process(r, c);
                    line_open = 0;
                    if (end_line(r)) return 1;
                    continue;
                }
                line_open = 0;
                if (end_line(r)) return 1;
            }
            process(r, c);
            line_open = 1;
            if (c == '\r') {
                cr = 1;
            } else if (c == '\n') {
                line_open = 0;
                if (end_line(r)) return 1;
            }
        }
        if (final) break;
    }
    if (cr || line_open) {
        if (end_line(r)) return 1;
    }
    /* end of input: an unfinished field (an unclosed quote) still makes a row */
    if (r->field_len != 0 || r->state == AUV_CSV_IN_QUOTED_FIELD) {
        save_field(r);
        end_row(r);
    }
    return 0;
}

int auv_read_floor_csv(const char *path, AuvSpline *s, char *why)
{
    s->loaded = 0;
    s->n = 0;
    s->path[0] = '\0';
    if (!path || !path[0]) {
        snprintf(why, AUV_SEABED_WHY, "seabed kind 'csv' needs csv_path, a file of x,z floor points");
        return 1;
    }
    AuvCsvReader *r = &s->reader;
    memset(r, 0, sizeof *r);
    r->path = path;
    r->s = s;
    r->why = why;
    r->state = AUV_CSV_START_RECORD;
    auv_repr_string(path, strlen(path), r->path_repr, sizeof r->path_repr);
    start_row(r);
    if (!is_regular_file(path)) {
        snprintf(why, AUV_SEABED_WHY, "seabed csv file %s does not exist", r->path_repr);
        return 1;
    }
    errno = 0;
    FILE *f = fopen(path, "rb");
    if (!f) {
        snprintf(why, AUV_SEABED_WHY, "seabed csv file %s cannot be read: [Errno %d] %s: %s", r->path_repr, errno,
                 strerror(errno), r->path_repr);
        return 1;
    }
    int failed = read_file(r, f);
    fclose(f);
    if (failed) return 1;
    if (r->row_error) {
        snprintf(why, AUV_SEABED_WHY, "%s", r->row_message);
        return 1;
    }
    if (r->points == 0) {
        snprintf(why, AUV_SEABED_WHY, "seabed csv file %s contains no points", r->path_repr);
        return 1;
    }
    if (r->points < 4) {
        snprintf(why, AUV_SEABED_WHY, "seabed csv file %s has %ld points; a cubic spline needs at least 4",
                 r->path_repr, r->points);
        return 1;
    }
    if (r->over_capacity) {
        snprintf(why, AUV_SEABED_WHY,
                 "seabed csv file %s has %ld points; the native plant holds at most %d (AUV_SPLINE_CAPACITY)",
                 r->path_repr, r->points, AUV_SPLINE_CAPACITY);
        return 1;
    }
    s->n = r->points;
    build_spline(s);
    size_t len = strlen(path);
    memcpy(s->path, path, len + 1);
    s->loaded = 1;
    return 0;
}
