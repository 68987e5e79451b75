/*
 * Bare-metal start of the STM32F405 (Cortex-M4F) build of the exported controller, for QEMU's
 * netduinoplus2 board and the real chip alike: the vector table, the reset handler (.data copied from
 * flash, .bss zeroed, the FPU switched on, main called), ARM semihosting calls (BKPT 0xAB: files on the
 * host that runs QEMU, and the exit), and the heap newlib's malloc grows through _sbrk (its high-water
 * mark kept for the RAM report).
 */
#include <stddef.h>
#include <stdint.h>

#include "mcu_support.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack, _heap_start, _heap_end;
int main(void);

int dk_semihost(int op, const void *arg) {
    register int r0 __asm("r0") = op;
    register const void *r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void dk_exit(int status) {
    /* SYS_EXIT_EXTENDED (0x20): [reason ADP_Stopped_ApplicationExit, exit status] */
    uint32_t block[2] = {0x20026u, (uint32_t)status};
    dk_semihost(0x20, block);
    for (;;) {
    }
}

static char *heap_top = (char *)&_heap_start;
unsigned long dk_heap_bytes(void) { return (unsigned long)(heap_top - (char *)&_heap_start); }

/* newlib's malloc grows the heap here, up to the stack's region */
void *_sbrk(ptrdiff_t incr) {
    char *prev = heap_top;
    if (heap_top + incr > (char *)&_heap_end) return (void *)-1;
    heap_top += incr;
    return prev;
}

void Reset_Handler(void) {
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
    /* CPACR: full access to CP10 and CP11 (the FPU) */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm volatile("dsb\n\tisb" ::: "memory");
    dk_exit(main());
}

static void Fault_Handler(void) { dk_exit(99); }

/* the initial stack pointer, then the handlers: reset, NMI, hard fault, memory, bus, usage fault */
__attribute__((section(".isr_vector"), used)) static const void *const vectors[16] = {
    &_estack,      (const void *)Reset_Handler, (const void *)Fault_Handler, (const void *)Fault_Handler,
    (const void *)Fault_Handler, (const void *)Fault_Handler, (const void *)Fault_Handler,
};
