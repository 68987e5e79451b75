/*
 * STM32F405 (the Crazyflie 2.x flight MCU): 1 MB flash at 0x08000000 (read at 0 too), 128 KB SRAM at
 * 0x20000000, 64 KB CCM at 0x10000000 (not used here). Everything the controller keeps lives in SRAM:
 * .data and .bss, then the heap (DAQP's workspace, malloc'd once by dkmpc_init), then the stack, a fixed
 * DKMPC_STACK_BYTES at the top (painted and scanned by the harness for its high-water mark).
 */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
    SRAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
    CCM   (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}

_stack_bytes = DEFINED(DKMPC_STACK_BYTES) ? DKMPC_STACK_BYTES : 16K;
_estack = ORIGIN(SRAM) + LENGTH(SRAM);
_sstack = _estack - _stack_bytes;

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
    .text :
    {
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH
    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH
    _sidata = LOADADDR(.data);
    .data :
    {
        . = ALIGN(8);
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(8);
        _edata = .;
    } > SRAM AT > FLASH
    .bss (NOLOAD) :
    {
        . = ALIGN(8);
        _sbss = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(8);
        _ebss = .;
    } > SRAM
    _heap_start = ALIGN(_ebss, 8);
    _heap_end = _sstack;
    ASSERT(_heap_start <= _heap_end, "no room left in SRAM for the heap and the stack")
}
