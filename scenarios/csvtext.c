/* Blocks of doubles as CSV text: the bytes of Python's "%.17g" % value, fast.
 *
 * scenarios/csvtext.py compiles this file (on first use, into the user's cache) and checks it
 * against Python on tricky values before using it; without a C compiler Python formats.
 *
 * One value (g17): 17 significant digits, correctly rounded, in the layout of C's and Python's
 * %g (fixed for decimal exponents -4 .. 16, else d.ddde+XX; trailing zeros and a bare point
 * removed). The digits come from one or two long double (64-bit mantissa) multiplications:
 * N = |v| 10^(16-k) with k = floor(log10 |v|) is in [1e16, 1e17) < 2^57, and each rounding
 * costs at most 2^-64 relative, so the computed N is within 0.011 of the exact product. Where
 * its fractional part is within 1/16 of one half (the rounding direction could then differ
 * from the exact one), and for zero, non-finite, tiny or huge values, snprintf("%.17g"), which
 * glibc and the BSD libcs compute exactly, writes the value instead. Without a 64-bit long
 * double mantissa every value goes through snprintf.
 */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if defined(LDBL_MANT_DIG) && LDBL_MANT_DIG >= 64
#define WACROBOT_FAST_DIGITS 1
#else
#define WACROBOT_FAST_DIGITS 0
#endif

/* Longest text of one value: "-2.2250738585072014e-308" (24 characters). */
#define VALUE_MAX 32

static int exact_g17(double v, char *out)
{
    if (isnan(v)) {                 /* Python writes "nan" whatever the sign bit */
        memcpy(out, "nan", 3);
        return 3;
    }
    return snprintf(out, VALUE_MAX, "%.17g", v);
}

#if WACROBOT_FAST_DIGITS
static const long double POW10[28] = {
    1e0L, 1e1L, 1e2L, 1e3L, 1e4L, 1e5L, 1e6L, 1e7L, 1e8L, 1e9L, 1e10L, 1e11L, 1e12L, 1e13L,
    1e14L, 1e15L, 1e16L, 1e17L, 1e18L, 1e19L, 1e20L, 1e21L, 1e22L, 1e23L, 1e24L, 1e25L,
    1e26L, 1e27L};                  /* exact: 5^27 < 2^64 */
#endif

/* The text of "%.17g" % v in out (not terminated); returns its length. */
static int g17(double v, char *out)
{
#if WACROBOT_FAST_DIGITS
    double a = fabs(v);
    if (!(a >= 1e-30 && a <= 1e30))
        return exact_g17(v, out);
    int k = (int)floor(log10(a));
    uint64_t n = 0;
    for (int tries = 0;; tries++) {
        int s = 16 - k;             /* -15 .. 47 */
        long double x = (long double)a;
        if (s < 0)
            x /= POW10[-s];
        else if (s <= 27)
            x *= POW10[s];
        else
            x = x * POW10[27] * POW10[s - 27];
        if (x < 1e16L || x >= 1e17L) {  /* log10 was one off */
            if (tries == 2)
                return exact_g17(v, out);
            k += x < 1e16L ? -1 : 1;
            continue;
        }
        long double whole = floorl(x), frac = x - whole;
        if (frac > 0.4375L && frac < 0.5625L)
            return exact_g17(v, out);
        n = (uint64_t)whole + (frac > 0.5L);
        break;
    }
    if (n == 100000000000000000ULL) {   /* rounded up to the next power of ten */
        n = 10000000000000000ULL;
        k += 1;
    }
    char d[17];
    for (int i = 16; i >= 0; i--) {
        d[i] = (char)('0' + n % 10);
        n /= 10;
    }
    int last = 16;                  /* last significant digit */
    while (last > 0 && d[last] == '0')
        last--;
    char *p = out;
    if (v < 0)
        *p++ = '-';
    if (k >= -4 && k < 17) {        /* fixed notation */
        if (k >= 0) {
            memcpy(p, d, (size_t)k + 1);
            p += k + 1;
            if (last > k) {
                *p++ = '.';
                memcpy(p, d + k + 1, (size_t)(last - k));
                p += last - k;
            }
        } else {
            *p++ = '0';
            *p++ = '.';
            for (int i = 0; i < -k - 1; i++)
                *p++ = '0';
            memcpy(p, d, (size_t)last + 1);
            p += last + 1;
        }
    } else {                        /* d.ddde+XX */
        *p++ = d[0];
        if (last > 0) {
            *p++ = '.';
            memcpy(p, d + 1, (size_t)last);
            p += last;
        }
        *p++ = 'e';
        *p++ = k < 0 ? '-' : '+';
        int e = k < 0 ? -k : k;
        if (e >= 100)
            *p++ = (char)('0' + e / 100);
        *p++ = (char)('0' + e / 10 % 10);
        *p++ = (char)('0' + e % 10);
    }
    return (int)(p - out);
#else
    return exact_g17(v, out);
#endif
}

/* t = value / 10^digits in exact decimal, no trailing zeros, no bare point
 * (scenarios.csvtext.decimal_times). |value| < 2^62 and digits <= 18 (the caller checks). */
static int time_text(long long value, long long scale, int digits, char *out)
{
    char *p = out;
    unsigned long long u = (unsigned long long)value;
    if (value < 0) {
        *p++ = '-';
        u = 0ULL - u;
    }
    unsigned long long whole = u / (unsigned long long)scale;
    unsigned long long frac = u % (unsigned long long)scale;
    char buf[24];
    int n = 0;
    do {
        buf[n++] = (char)('0' + whole % 10);
        whole /= 10;
    } while (whole);
    while (n)
        *p++ = buf[--n];
    if (digits > 0 && frac) {
        char f[20];
        for (int i = digits - 1; i >= 0; i--) {
            f[i] = (char)('0' + frac % 10);
            frac /= 10;
        }
        int len = digits;
        while (f[len - 1] == '0')
            len--;
        *p++ = '.';
        memcpy(p, f, (size_t)len);
        p += len;
    }
    return (int)(p - out);
}

/* Test hook: the text of one value, terminated. */
int wacrobot_g17(double v, char *out)
{
    int n = g17(v, out);
    out[n] = '\0';
    return n;
}

/* Rows of an n x m row-major block as CSV lines ("v,v,...\n") into out; with times != 0 each
 * line starts with the time text of (start + (first + i) step) / 10^digits and a comma. A value
 * whose bits equal the one above it takes the text written above (the same bytes). Returns the
 * number of bytes written, or -1 if capacity is too small (nothing useful written). */
long wacrobot_format_rows(const double *block, long n, long m, int times, long long start,
                          long long step, long long first, int digits, char *out,
                          long capacity)
{
    long long scale = 1;
    for (int i = 0; i < digits; i++)
        scale *= 10;
    long row_max = m * (VALUE_MAX + 1) + 48;
    long *pos = malloc(sizeof(long) * (size_t)(m > 0 ? m : 1));
    int *len = malloc(sizeof(int) * (size_t)(m > 0 ? m : 1));
    if (pos == NULL || len == NULL) {
        free(pos);
        free(len);
        return -1;
    }
    const uint64_t *bits = (const uint64_t *)(const void *)block;
    long at = 0;
    for (long i = 0; i < n; i++) {
        if (capacity - at < row_max) {
            at = -1;
            break;
        }
        char *line = out + at;
        char *p = line;
        if (times) {
            p += time_text(start + (first + i) * step, scale, digits, p);
            if (m > 0)
                *p++ = ',';
        }
        for (long j = 0; j < m; j++) {
            if (j > 0)
                *p++ = ',';
            long here = at + (long)(p - line);
            if (i > 0 && bits[i * m + j] == bits[(i - 1) * m + j]) {
                memcpy(p, out + pos[j], (size_t)len[j]);
            } else {
                len[j] = g17(block[i * m + j], p);
            }
            pos[j] = here;
            p += len[j];
        }
        *p++ = '\n';
        at += (long)(p - line);
    }
    free(pos);
    free(len);
    return at;
}
