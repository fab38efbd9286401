/* See report.h.  Single precision only (built with -Wdouble-promotion: no double code). */
#include "report.h"

#include <string.h>

#include "board.h"

#define LINE 256
static char line[LINE];
static unsigned len;

static void put(char c)
{
    if (len < LINE - 2) {
        line[len++] = c;
    }
}

void rep_str(const char *s)
{
    while (*s) {
        put(*s++);
    }
}

void rep_uint(uint32_t v)
{
    char d[10];
    int n = 0;
    do {
        d[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) {
        put(d[--n]);
    }
}

void rep_int(long v)
{
    if (v < 0) {
        put('-');
        rep_uint((uint32_t)(-(v + 1)) + 1u);
    } else {
        rep_uint((uint32_t)v);
    }
}

void rep_hex(uint32_t v)
{
    int i;
    for (i = 28; i >= 0; i -= 4) {
        put("0123456789abcdef"[(v >> i) & 15u]);
    }
}

void rep_bits(float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    rep_hex(u);
}

void rep_fixed(float v, int decimals)
{
    uint32_t scale = 1u, ip, fp, rounded;
    int i;
    if (v != v) {
        rep_str("nan");
        return;
    }
    if (v < 0.0F) {
        put('-');
        v = -v;
    }
    if (v >= 4.0e9F) {
        rep_str("inf");
        return;
    }
    for (i = 0; i < decimals; ++i) {
        scale *= 10u;
    }
    ip = (uint32_t)v;
    /* the fraction, rounded to the decimals asked for (carry into the integer part) */
    rounded = (uint32_t)((v - (float)ip) * (float)scale + 0.5F);
    if (rounded >= scale) {
        ip += 1u;
        rounded -= scale;
    }
    fp = rounded;
    rep_uint(ip);
    if (decimals > 0) {
        char d[10];
        put('.');
        for (i = decimals - 1; i >= 0; --i) {
            d[i] = (char)('0' + fp % 10u);
            fp /= 10u;
        }
        for (i = 0; i < decimals; ++i) {
            put(d[i]);
        }
    }
}

void rep_end(void)
{
    line[len++] = '\n';
    line[len] = '\0';
    board_puts(line);
    len = 0;
}
