/* Linker script for QEMU's mps2-an386 (ARM MPS2 board with the AN386 FPGA image: a
 * Cortex-M4 with the single-precision FPU).  Memory map of AN386 (ARM DAI 0386):
 *   0x00000000  4 MB ZBT SSRAM1: code and read-only data ("FLASH" here; QEMU loads the ELF there)
 *   0x20000000  4 MB ZBT SSRAM2/3: data, bss, stack ("RAM")
 * The regions are declared smaller than the board's so that the firmware fits a
 * typical Cortex-M4F part (256 KB flash, 64 KB RAM); the measured firmware needs far less.
 * A real part: change ORIGIN/LENGTH (and nothing else). */

ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 256K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 64K
}

STACK_SIZE = DEFINED(STACK_SIZE) ? STACK_SIZE : 8K;

SECTIONS
{
    .text :
    {
        KEEP(*(.isr_vector))        /* the vector table must come first (VTOR = 0 at reset) */
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx :                    /* unwind tables (C code built with -fno-asynchronous-unwind-tables has none) */
    {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > FLASH

    .data :
    {
        . = ALIGN(4);
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > FLASH
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        __bss_start = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM

    .stack (NOLOAD) :
    {
        . = ALIGN(8);
        __stack_limit = .;
        . = . + STACK_SIZE;
        . = ALIGN(8);
        __stack_top = .;
    } > RAM

    /DISCARD/ : { *(.ARM.attributes.discarded) }
}
