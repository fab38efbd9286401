/* The four things the example firmware needs from a board (no HAL):
 *   board_init()    start the cycle counter
 *   board_ticks()   a free-running counter, for measuring the cost of a step
 *   board_puts(s)   write a NUL-terminated string (a UART, RTT, semihosting, ...)
 *   board_exit(rc)  stop (an emulator exits with rc; hardware would reset or idle)
 * qemu/board_qemu.c implements them for QEMU's mps2-an386 (semihosting and SysTick). */
#ifndef WMRGEN_BOARD_H
#define WMRGEN_BOARD_H

#include <stdint.h>

void board_init(void);
/* Elapsed counter ticks between two readings a, b (a taken first). */
uint32_t board_ticks(void);
uint32_t board_elapsed(uint32_t a, uint32_t b);
void board_puts(const char *s);
/* The command line the firmware was started with (semihosting SYS_GET_CMDLINE); "" if none. */
const char *board_cmdline(void);
void board_exit(int rc) __attribute__((noreturn));

#endif
