/* Call counters of the generated functions the stepper uses (a measurement build:
 * make COUNT_CALLS=1 links support/count_calls.c with -Wl,--wrap=<function>, so every
 * call from the stepper to the dynamics goes through a counter).  The paper model only. */
#ifndef WMRGEN_COUNT_CALLS_H
#define WMRGEN_COUNT_CALLS_H

enum { CNT_RHS, CNT_CROSSING, CNT_FIRST_CROSSING, CNT_RESET, CNT_SLIP_VELOCITIES, CNT_SELECT, CNT_N };
extern unsigned long wm_calls[CNT_N];
extern const char *const wm_call_names[CNT_N];

#endif
