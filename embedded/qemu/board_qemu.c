/* board.h for QEMU's mps2-an386: output and exit through ARM semihosting (the debugger
 * interface: `bkpt 0xAB`; QEMU needs -semihosting-config enable=on,target=native), the
 * counter from SysTick.
 *
 * SysTick runs from the processor clock (CLKSOURCE = 1; 25 MHz on the MPS2).  Under
 * `qemu-system-arm -icount shift=0` the virtual clock advances 1 ns per executed
 * instruction, so one SysTick tick (40 ns) is 40 instructions: the firmware reports
 * ticks, and a calibration loop of known length (main.c) gives the ratio.  Without
 * -icount the ticks follow the host's wall clock and mean nothing.
 * (The DWT cycle counter, the usual choice on hardware, reads zero on QEMU's Cortex-M.) */
#include "board.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

/* Semihosting operations (ARM, "Semihosting for AArch32 and AArch64", version 2). */
#define SYS_WRITE0 0x04
#define SYS_GET_CMDLINE 0x15
#define SYS_EXIT 0x18
#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATION_EXIT 0x20026
#define ADP_STOPPED_RUN_TIME_ERROR 0x20023

static int semihost(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void board_init(void)
{
    SYST_RVR = 0x00FFFFFFu; /* the full 24-bit range */
    SYST_CVR = 0u;
    SYST_CSR = 5u;          /* ENABLE | CLKSOURCE (processor clock); no interrupt */
}

uint32_t board_ticks(void)
{
    return SYST_CVR;
}

uint32_t board_elapsed(uint32_t a, uint32_t b)
{
    return (a - b) & 0x00FFFFFFu; /* SysTick counts down, modulo 2^24 */
}

void board_puts(const char *s)
{
    (void)semihost(SYS_WRITE0, s);
}

const char *board_cmdline(void)
{
    static char buf[128];
    struct {
        char *buf;
        int len;
    } block;
    block.buf = buf;
    block.len = (int)sizeof buf - 1;
    if (semihost(SYS_GET_CMDLINE, &block) != 0) {
        buf[0] = '\0';
    }
    return buf;
}

void board_exit(int rc)
{
    /* SYS_EXIT_EXTENDED carries the exit code (QEMU exits with it); SYS_EXIT only tells
     * success from failure, the fallback. */
    const int block[2] = {ADP_STOPPED_APPLICATION_EXIT, rc};
    (void)semihost(SYS_EXIT_EXTENDED, block);
    (void)semihost(SYS_EXIT, (const void *)(rc == 0 ? ADP_STOPPED_APPLICATION_EXIT : ADP_STOPPED_RUN_TIME_ERROR));
    for (;;) {
    }
}
