/*
 * auv_seabed.h: the seabed profiles z*(x) (m, positive down) of auv_cosim/seabed.py in C.
 *
 * Line, parabola, quasi-sinusoid, the seeded random rough floor and the natural cubic spline
 * through a CSV file's points, each with z, z' and z'' at once and an upper bound of |z''|, operation
 * for operation as the Python profiles, so that the native plant's floor is the library's to the
 * last bit.
 *
 *   AuvProfile   plain data (part of the FMU state): the kind, its parameters, the random floor's
 *                32 terms, the curvature bound.
 *   AuvSpline    the spline table of a CSV floor: up to AUV_SPLINE_CAPACITY points, with the path it
 *                was read from.  It follows from csv_path, so it is not part of the FMU state: it
 *                lives in the instance's work space, filled at exitInitializationMode.
 *
 * auv_read_floor_csv reads a file as seabed.read_floor_csv does (Python's csv module's rules for
 * quotes and line ends, str.strip, float(), UTF-8), with the same messages; the spline
 * coefficients are scipy's CubicSpline(x, z, bc_type="natural") (the tridiagonal system solved as
 * LAPACK's dgtsv does, with its pivoting, then CubicHermiteSpline's coefficients), and a lookup
 * is a bisection (O(log N)).
 */
#ifndef AUV_SEABED_H
#define AUV_SEABED_H

#include <stddef.h>
#include <stdint.h>

#include "auv_random.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

typedef enum { AUV_SEABED_LINE = 0, AUV_SEABED_PARABOLA, AUV_SEABED_SINUSOID, AUV_SEABED_CSV, AUV_SEABED_RANDOM,
               AUV_SEABED_KINDS } AuvSeabedKind;

#define AUV_ROUGH_COMPONENTS 32 /* RandomRoughFloor.components */
#define AUV_ROUGH_BAND 8.0      /* RandomRoughFloor.band */
#define AUV_SPLINE_CAPACITY 131072
#define AUV_PATH_CAPACITY 1024
#define AUV_SEABED_WHY 1024

typedef struct {
    int kind; /* AuvSeabedKind */
    double z0;
    double t;              /* line: tan(slope); sinusoid and random: tan(mean_slope) */
    double curvature, length_scale; /* parabola */
    double period, u0, amplitude, k; /* sinusoid: k = 2 pi / (period u0) */
    double a[AUV_ROUGH_COMPONENTS], k_i[AUV_ROUGH_COMPONENTS], phi[AUV_ROUGH_COMPONENTS]; /* random */
    double curvature_bound; /* 1/m */
} AuvProfile;

#define AUV_CSV_CHUNK 8192 /* io.TextIOWrapper's chunk: the unit in which decoding errors surface */
#define AUV_CSV_CELL 4096  /* bytes kept of each of the first two cells of a row */

typedef enum { AUV_CSV_START_RECORD, AUV_CSV_START_FIELD, AUV_CSV_IN_FIELD, AUV_CSV_IN_QUOTED_FIELD,
               AUV_CSV_QUOTE_IN_QUOTED_FIELD, AUV_CSV_EAT_CRNL } AuvCsvState;

/* The reader's work space while a file is read (csv.reader's state and read_floor_csv's loop). */
typedef struct {
    const char *path;
    char path_repr[300]; /* repr(path), cut beyond 300 bytes (messages are at most 512) */
    char *why;
    struct AuvSplineTag *s;
    /* csv.reader (excel dialect) */
    int state;        /* AuvCsvState */
    long field_len;   /* code points of the field being read */
    int field_count;  /* fields of the row so far */
    int any_text;     /* some field of the row has a non-space character */
    char cell[2][AUV_CSV_CELL];
    size_t cell_len[2];
    int cell_overflow[2];
    int csv_error;    /* field limit passed: raised at the end of the line */
    /* read_floor_csv's loop */
    long row;         /* rows read (the line number of its messages) */
    int seen_row;
    int row_error;    /* the first ValueError of the loop, kept in row_message */
    char row_message[AUV_SEABED_WHY];
    long points;
    int over_capacity;
    double last_x;
    /* one chunk of bytes (with the incomplete UTF-8 tail of the last one in front) and its code points */
    unsigned char data[AUV_CSV_CHUNK + 4];
    uint32_t cps[AUV_CSV_CHUNK + 4];
} AuvCsvReader;

typedef struct AuvSplineTag {
    int loaded;                   /* 1: the table below is the file `path` */
    char path[AUV_PATH_CAPACITY]; /* the csv_path it was read from */
    long n;                       /* points */
    double ends[6];               /* x0, z0, z'(x0), xn, zn, z'(xn) */
    double curvature_bound;
    double x[AUV_SPLINE_CAPACITY];
    double z[AUV_SPLINE_CAPACITY];
    /* per interval i: z = ((c3 t + c2) t + c1) t + c0, t = x - x_i (work arrays while solving) */
    double c3[AUV_SPLINE_CAPACITY], c2[AUV_SPLINE_CAPACITY], c1[AUV_SPLINE_CAPACITY], c0[AUV_SPLINE_CAPACITY];
    AuvCsvReader reader;
} AuvSpline;

/* The flat parameters make_profile takes. */
typedef struct {
    const char *kind;
    double slope, curvature, length_scale, period, u0, amplitude, mean_slope, z0, rms, wavelength;
    long seed;
    const char *csv_path;
} AuvSeabedParams;

/* make_profile: 0 and *out on success; else the ValueError's message in why (AUV_SEABED_WHY bytes).
 * For kind csv the file is read into *spline (which must not be NULL then) unless read_file is 0, in
 * which case the spline already loaded from the same path is used (or the call fails). */
int auv_make_profile(const AuvSeabedParams *params, AuvProfile *out, AuvSpline *spline, int read_file, char *why);

/* z, dz, d2z of the profile at x (the spline table for kind csv). */
void auv_profile_eval(const AuvProfile *p, const AuvSpline *spline, double x, double out[3]);
double auv_profile_z(const AuvProfile *p, const AuvSpline *spline, double x);
/* InclinedLine.closest: the abscissa of the line's point closest to (x_c, z_c). */
double auv_line_closest(const AuvProfile *p, double x_c, double z_c);

/* read_floor_csv + SplineFloor: read `path` into the table; 0, or 1 with the message in why. */
int auv_read_floor_csv(const char *path, AuvSpline *spline, char *why);

int auv_profile_valid(const AuvProfile *p);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_SEABED_H */
