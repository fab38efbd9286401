/* Minimal start-up for a Cortex-M4F (no CMSIS, no HAL): the vector table, the reset
 * handler (FPU on, .data copied from flash, .bss zeroed, main called) and fault
 * handlers that report through semihosting and stop the emulator with a failure.
 *
 * On hardware, keep this file and replace board_exit() (qemu/board_qemu.c) by a reset or
 * an endless loop. */
#include <stdint.h>

#include "board.h"

extern uint32_t __data_load[], __data_start[], __data_end[], __bss_start[], __bss_end[], __stack_top[];
int main(void);
void Reset_Handler(void);
void Fault_Handler(void);
void Default_Handler(void);

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

/* The core's exceptions (16 entries: no device interrupts are used). */
__attribute__((section(".isr_vector"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(uintptr_t)__stack_top, /* 0: initial stack pointer */
    Reset_Handler,                          /* 1: reset */
    Default_Handler,                        /* 2: NMI */
    Fault_Handler,                          /* 3: HardFault */
    Fault_Handler,                          /* 4: MemManage */
    Fault_Handler,                          /* 5: BusFault */
    Fault_Handler,                          /* 6: UsageFault (e.g. an FPU instruction with the FPU off) */
    0, 0, 0, 0,                             /* 7-10: reserved */
    Default_Handler,                        /* 11: SVCall */
    Default_Handler,                        /* 12: DebugMonitor */
    0,                                      /* 13: reserved */
    Default_Handler,                        /* 14: PendSV */
    Default_Handler,                        /* 15: SysTick (not enabled: the counter is only read) */
};

void Reset_Handler(void)
{
    uint32_t *src = __data_load, *dst = __data_start;
    /* CP10 and CP11 (the FPU) full access, before any floating-point instruction runs.
     * Nothing in this function uses the FPU: it is built from integer code only. */
    SCB_CPACR |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    while (dst < __data_end) {
        *dst++ = *src++;
    }
    for (dst = __bss_start; dst < __bss_end; ++dst) {
        *dst = 0;
    }
    board_exit(main());
}

void Fault_Handler(void)
{
    board_puts("FAULT: a HardFault/MemManage/BusFault/UsageFault exception\n");
    board_exit(99);
}

void Default_Handler(void)
{
    board_puts("FAULT: unexpected exception\n");
    board_exit(98);
}
