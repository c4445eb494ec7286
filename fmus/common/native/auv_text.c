/*
 * auv_text.c: repr() of floats and strings and float() of text, as Python does them (auv_text.h).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "auv_text.h"

void auv_append(char *buffer, size_t capacity, const char *format, ...)
{
    size_t used = strlen(buffer);
    if (used + 1 >= capacity) return;
    va_list args;
    va_start(args, format);
    vsnprintf(buffer + used, capacity - used, format, args);
    va_end(args);
}

/* ---- repr(float) --------------------------------------------------------------------------------- */

/* The digits and decimal exponent of x > 0 printed with `precision` significant digits ("%.*e"):
 * the digits of the mantissa whatever the locale's decimal point. */
static int scientific(double x, int precision, char digits[24], int *exponent)
{
    char text[64];
    snprintf(text, sizeof text, "%.*e", precision - 1, x);
    int n = 0;
    const char *p = text;
    for (; *p && *p != 'e' && *p != 'E'; p++)
        if (*p >= '0' && *p <= '9' && n < 23) digits[n++] = *p;
    digits[n] = '\0';
    *exponent = *p ? (int)strtol(p + 1, NULL, 10) : 0;
    return n;
}

char *auv_repr_double(double x, char *out)
{
    if (isnan(x)) {
        strcpy(out, "nan");
        return out;
    }
    char *p = out;
    if (signbit(x)) {
        *p++ = '-';
        x = -x;
    }
    if (isinf(x)) {
        strcpy(p, "inf");
        return out;
    }
    if (x == 0.0) {
        strcpy(p, "0.0");
        return out;
    }
    /* the shortest correctly rounded digits that read back as x (Python's repr, dtoa mode 0) */
    char digits[24];
    int exponent = 0, n = 0;
    for (int precision = 1; precision <= 17; precision++) {
        n = scientific(x, precision, digits, &exponent);
        char back[64];
        snprintf(back, sizeof back, "%se%d", digits, exponent - (n - 1)); /* no decimal point: any locale */
        if (strtod(back, NULL) == x) break;
    }
    while (n > 1 && digits[n - 1] == '0') digits[--n] = '\0';
    int point = exponent + 1; /* digits d1 d2 ... with the decimal point after `point` of them */
    if (point > -4 && point <= 16) {
        if (point <= 0) {
            *p++ = '0';
            *p++ = '.';
            for (int i = 0; i < -point; i++) *p++ = '0';
            memcpy(p, digits, (size_t)n);
            p += n;
        } else if (point >= n) {
            memcpy(p, digits, (size_t)n);
            p += n;
            for (int i = n; i < point; i++) *p++ = '0';
            *p++ = '.';
            *p++ = '0';
        } else {
            memcpy(p, digits, (size_t)point);
            p += point;
            *p++ = '.';
            memcpy(p, digits + point, (size_t)(n - point));
            p += n - point;
        }
        *p = '\0';
    } else {
        *p++ = digits[0];
        if (n > 1) {
            *p++ = '.';
            memcpy(p, digits + 1, (size_t)(n - 1));
            p += n - 1;
        }
        sprintf(p, "e%c%02d", exponent < 0 ? '-' : '+', exponent < 0 ? -exponent : exponent);
    }
    return out;
}

/* ---- repr(str) ----------------------------------------------------------------------------------- */

/* One code point of UTF-8 at s (n bytes left): its length, or 0 for an invalid sequence. */
static int decode(const unsigned char *s, size_t n, uint32_t *cp)
{
    unsigned c = s[0];
    if (c < 0x80) {
        *cp = c;
        return 1;
    }
    int len = c >= 0xF0 ? 4 : c >= 0xE0 ? 3 : c >= 0xC2 ? 2 : 0;
    if (len == 0 || c > 0xF4 || (size_t)len > n) return 0;
    uint32_t v = c & (0x7Fu >> len);
    for (int i = 1; i < len; i++) {
        if ((s[i] & 0xC0) != 0x80) return 0;
        v = (v << 6) | (s[i] & 0x3Fu);
    }
    if ((len == 3 && (v < 0x800 || (v >= 0xD800 && v <= 0xDFFF))) || (len == 4 && (v < 0x10000 || v > 0x10FFFF)))
        return 0;
    *cp = v;
    return len;
}

int auv_is_space(uint32_t c)
{
    return (c >= 0x09 && c <= 0x0D) || (c >= 0x1C && c <= 0x20) || c == 0x85 || c == 0xA0 || c == 0x1680 ||
           (c >= 0x2000 && c <= 0x200A) || c == 0x2028 || c == 0x2029 || c == 0x202F || c == 0x205F || c == 0x3000;
}

/* str.isprintable() of a non-ASCII code point, for the common non-printable classes (controls,
 * separators, format characters, private use, non-characters). */
static int printable(uint32_t c)
{
    if (c < 0xA1 || c == 0xAD || auv_is_space(c)) return 0;
    if ((c >= 0x600 && c <= 0x605) || c == 0x61C || c == 0x6DD || c == 0x70F || c == 0x180E) return 0;
    if ((c >= 0x200B && c <= 0x200F) || (c >= 0x202A && c <= 0x202E) || (c >= 0x2060 && c <= 0x206F)) return 0;
    if ((c >= 0xE000 && c <= 0xF8FF) || c == 0xFEFF || (c >= 0xFFF0 && c <= 0xFFFB) || (c & 0xFFFE) == 0xFFFE)
        return 0;
    if (c >= 0xF0000) return 0;
    return 1;
}

void auv_repr_string(const char *text, size_t len, char *out, size_t capacity)
{
    const unsigned char *s = (const unsigned char *)text;
    int has_single = memchr(s, '\'', len) != NULL, has_double = memchr(s, '"', len) != NULL;
    char quote = has_single && !has_double ? '"' : '\'';
    size_t o = 0, limit = capacity > 8 ? capacity - 5 : 0; /* room for "...", the quote and NUL */
    if (capacity == 0) return;
    if (limit == 0) {
        out[0] = '\0';
        return;
    }
    out[o++] = quote;
    for (size_t i = 0; i < len;) {
        char piece[16];
        uint32_t cp;
        int n = decode(s + i, len - i, &cp);
        if (n == 0) { /* not UTF-8: the byte as an escape */
            snprintf(piece, sizeof piece, "\\x%02x", s[i]);
            n = 1;
        } else if (cp == (uint32_t)quote || cp == '\\') {
            piece[0] = '\\', piece[1] = (char)cp, piece[2] = '\0';
        } else if (cp == '\t' || cp == '\n' || cp == '\r') {
            piece[0] = '\\', piece[1] = cp == '\t' ? 't' : cp == '\n' ? 'n' : 'r', piece[2] = '\0';
        } else if (cp < 0x20 || cp == 0x7F) {
            snprintf(piece, sizeof piece, "\\x%02x", (unsigned)cp);
        } else if (cp < 0x80 || printable(cp)) {
            memcpy(piece, s + i, (size_t)n);
            piece[n] = '\0';
        } else if (cp <= 0xFF) {
            snprintf(piece, sizeof piece, "\\x%02x", (unsigned)cp);
        } else if (cp <= 0xFFFF) {
            snprintf(piece, sizeof piece, "\\u%04x", (unsigned)cp);
        } else {
            snprintf(piece, sizeof piece, "\\U%08x", (unsigned)cp);
        }
        size_t k = strlen(piece);
        if (o + k > limit) {
            memcpy(out + o, "...", 3);
            o += 3;
            break;
        }
        memcpy(out + o, piece, k);
        o += k;
        i += (size_t)n;
    }
    out[o++] = quote;
    out[o] = '\0';
}

/* ---- float(text) ---------------------------------------------------------------------------------- */

static int lower(int c) { return c >= 'A' && c <= 'Z' ? c + ('a' - 'A') : c; }

static int equals_nocase(const char *s, size_t len, const char *word)
{
    size_t n = strlen(word);
    if (len != n) return 0;
    for (size_t i = 0; i < n; i++)
        if (lower((unsigned char)s[i]) != word[i]) return 0;
    return 1;
}

static int is_digit(int c) { return c >= '0' && c <= '9'; }

/* digitpart: digit (["_"] digit)*, appended to digits (when not NULL); returns the characters read, 0
 * if there is no digitpart here (or an underscore is misplaced: then *bad is set). */
static size_t digitpart(const char *s, size_t len, char *digits, size_t *n_digits, size_t capacity, int *bad)
{
    size_t i = 0;
    if (i >= len || !is_digit((unsigned char)s[i])) return 0;
    for (;;) {
        if (digits && *n_digits < capacity) digits[*n_digits] = s[i];
        (*n_digits)++;
        i++;
        if (i < len && s[i] == '_') {
            if (i + 1 >= len || !is_digit((unsigned char)s[i + 1])) {
                *bad = 1;
                return 0;
            }
            i++;
        } else if (i >= len || !is_digit((unsigned char)s[i])) {
            return i;
        }
    }
}

#define MANTISSA_CAPACITY 4096

int auv_parse_float(const char *s, size_t len, double *value)
{
    size_t i = 0;
    int negative = 0;
    if (i < len && (s[i] == '+' || s[i] == '-')) negative = s[i++] == '-';
    const char *rest = s + i;
    size_t rest_len = len - i;
    if (equals_nocase(rest, rest_len, "inf") || equals_nocase(rest, rest_len, "infinity")) {
        *value = negative ? -HUGE_VAL : HUGE_VAL;
        return 1;
    }
    if (equals_nocase(rest, rest_len, "nan")) {
        *value = negative ? -NAN : NAN;
        return 1;
    }
    /* number: [digitpart] "." digitpart | digitpart ["."]; then [exponent] */
    char mantissa[MANTISSA_CAPACITY + 40];
    size_t n_int = 0, n_frac = 0;
    int bad = 0;
    size_t k = digitpart(rest, rest_len, mantissa, &n_int, MANTISSA_CAPACITY, &bad);
    if (bad) return 0;
    size_t pos = k;
    if (pos < rest_len && rest[pos] == '.') {
        pos++;
        size_t n_all = n_int;
        size_t f = digitpart(rest + pos, rest_len - pos, mantissa, &n_all, MANTISSA_CAPACITY, &bad);
        if (bad || (f == 0 && k == 0)) return 0; /* "." alone, or "1._5" */
        n_frac = n_all - n_int;
        pos += f;
    } else if (k == 0) {
        return 0;
    }
    long exponent = 0;
    if (pos < rest_len && (rest[pos] == 'e' || rest[pos] == 'E')) {
        pos++;
        int exp_negative = 0;
        if (pos < rest_len && (rest[pos] == '+' || rest[pos] == '-')) exp_negative = rest[pos++] == '-';
        char exp_digits[24];
        size_t n_exp = 0;
        size_t e = digitpart(rest + pos, rest_len - pos, exp_digits, &n_exp, 0, &bad);
        if (bad || e == 0) return 0;
        for (size_t j = 0; j < e; j++) /* saturating: strtod turns a huge exponent into inf or 0 */
            if (is_digit((unsigned char)rest[pos + j]) && exponent < 100000000L)
                exponent = exponent * 10 + (rest[pos + j] - '0');
        if (exp_negative) exponent = -exponent;
        pos += e;
    }
    if (pos != rest_len) return 0;
    size_t n_digits = n_int + n_frac;
    if (n_digits > MANTISSA_CAPACITY) return 0; /* longer than the cells the reader keeps */
    /* canonical form: [-]DIGITSe<exponent - fraction digits>, no decimal point (locale-independent) */
    char canonical[MANTISSA_CAPACITY + 48];
    size_t c = 0;
    if (negative) canonical[c++] = '-';
    memcpy(canonical + c, mantissa, n_digits);
    c += n_digits;
    snprintf(canonical + c, sizeof canonical - c, "e%ld", exponent - (long)n_frac);
    *value = strtod(canonical, NULL);
    return 1;
}
