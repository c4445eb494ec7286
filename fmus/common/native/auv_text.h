/*
 * auv_text.h: Python's text conventions in C, so that the native plant's messages read exactly as
 * the Python library's ValueError messages (which quote values with repr) and its floor files parse
 * as Python's float() parses them.
 *
 *   auv_repr_double     repr(float): the shortest digits that round-trip, fixed notation for
 *                       decimal exponents in [-4, 16), else d.ddde+XX; 'inf', 'nan'.
 *   auv_repr_string     repr(str) of UTF-8 text: quotes, backslash escapes, \xNN for controls.
 *   auv_parse_float     float(text) of a stripped cell: Python's grammar (digits with single
 *                       underscores between them, optional fraction and exponent, inf, infinity,
 *                       nan, case-insensitive), correctly rounded by the C library's strtod on a
 *                       canonical form without a decimal point (so the C locale does not matter).
 *   auv_is_space        str.isspace() of a code point (what str.strip() strips).
 *
 * No global state; nothing allocated.
 */
#ifndef AUV_TEXT_H
#define AUV_TEXT_H

#include <stddef.h>
#include <stdint.h>

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

#define AUV_REPR_DOUBLE 32 /* bytes enough for any repr(float) */

/* repr(x) into out (AUV_REPR_DOUBLE bytes); returns out. */
char *auv_repr_double(double x, char *out);

/* repr() of the UTF-8 text s (len bytes) into out (capacity bytes, always terminated; a longer result
 * is cut with "..." before the closing quote). */
void auv_repr_string(const char *s, size_t len, char *out, size_t capacity);

/* float() of s (len bytes, already stripped): 1 and *value on success, 0 when Python would raise. */
int auv_parse_float(const char *s, size_t len, double *value);

int auv_is_space(uint32_t code_point);

/* snprintf-like append to a NUL-terminated buffer of `capacity` bytes. */
void auv_append(char *buffer, size_t capacity, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_TEXT_H */
