/*
 * auv_altimeter.h: the altimeter geometry of auv_cosim/altimeter.py in C (paper Section 3.1).
 *
 * The closest floor point to the vehicle: closed form on the inclined line, else Newton's method on
 * g(s) = (s - x_c) + (z*(s) - z_c) z*'(s), warm-started from the last closest point, each step limited
 * and halved until the squared distance does not increase; when the vehicle is not within half the
 * floor's smallest radius of curvature, also the window scan for the global minimiser (_closest).
 * Then the altitude y, theta* = -atan(z*') and f = -d(theta*)/dt (altimeter_reading).  Operation for
 * operation as the Python functions, math.hypot included (CPython's correctly rounded vector norm).
 */
#ifndef AUV_ALTIMETER_H
#define AUV_ALTIMETER_H

#include "auv_seabed.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

#define AUV_SCAN_MAX 4096 /* _SCAN_MAX */

/* What Python would raise in the geometry, first one kept (0: none). */
typedef enum {
    AUV_MATH_OK = 0,
    AUV_MATH_DOMAIN,      /* ValueError: math domain error (sin, cos of an infinite argument) */
    AUV_MATH_NAN_TO_INT,  /* ValueError: cannot convert float NaN to integer (math.ceil, math.floor) */
    AUV_MATH_INF_TO_INT,  /* OverflowError: cannot convert float infinity to integer */
    AUV_MATH_INDEX        /* IndexError: tuple index out of range (the spline at x = NaN) */
} AuvMathError;

const char *auv_math_error_text(int error);

/* The floor as the altimeter sees it, with the work space of the window scan. */
typedef struct {
    const AuvProfile *profile;
    const AuvSpline *spline; /* kind csv */
    int error;               /* AuvMathError, sticky */
    double dist[AUV_SCAN_MAX + 1], margin[AUV_SCAN_MAX + 1];
} AuvFloor;

typedef struct {
    double altitude;   /* signed orthogonal distance y (m) */
    double closest_x;  /* x of the closest floor point (m) */
    double floor_z;    /* z*(x_c) (m) */
    double theta_star; /* rad */
    double f;          /* rad/s */
} AuvReading;

/* altimeter_reading(profile, x_c, z_c, x_dot, z_dot, s0): s0 is used when has_s0 (else x_c). */
AuvReading auv_altimeter_reading(AuvFloor *floor, double x_c, double z_c, double x_dot, double z_dot, int has_s0,
                                 double s0);

/* math.hypot(x, y) of CPython >= 3.10 (vector_norm): correctly rounded in all but rare cases. */
double auv_py_hypot(double x, double y);

/* z, z', z'' of the floor at x, flagging what Python's math would refuse. */
void auv_floor_eval(AuvFloor *floor, double x, double out[3]);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_ALTIMETER_H */
