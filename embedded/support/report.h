/* A line builder for reports, without printf (printf and its float formatting would
 * add 20-30 KB to the firmware; these helpers are a few hundred bytes).
 *
 *   rep_str("pose t="); rep_fixed(st.t, 3); rep_str(" x="); rep_fixed(st.x[0], 6); rep_end();
 *
 * rep_fixed rounds in single precision (for reading, good to about 7 digits);
 * rep_hex prints the exact bits of a float (for machines: 3f800000 is 1.0F). */
#ifndef WMRGEN_REPORT_H
#define WMRGEN_REPORT_H

#include <stdint.h>

void rep_str(const char *s);
void rep_int(long v);
void rep_uint(uint32_t v);
void rep_hex(uint32_t v);           /* 8 hex digits */
void rep_fixed(float v, int decimals); /* decimals 0..9; |v| < 4e9 */
void rep_bits(float v);             /* the IEEE 754 bits of v, 8 hex digits */
void rep_end(void);                 /* newline, and the line goes out (board_puts) */

#endif
