/*
 * Replay harness of the STM32F405 build (`dkmpc export --target cortex-m4f --verify`), run in QEMU
 * (-M netduinoplus2 -icount shift=0 -semihosting). It reads the recorded steps from the host file
 * dkmpc_mcu_in.bin, runs dkmpc_step on each, and writes the commands, statuses, DAQP iterations and the
 * SysTick ticks of each step to dkmpc_mcu_out.bin (dkmpc.export.mcu reads both; little-endian).
 *
 *   in:  int32 [magic, version, n, H], then n times float32 [x (12), ref ((H+1) x 12)]
 *   out: int32 [magic, version, dkmpc_init's flag, sizeof(dkmpc_t)], then n times
 *        [float32 u (4), int32 status, int32 iterations, uint32 ticks], then uint32 [ticks of nothing,
 *        ticks of SPIN_SHORT and of SPIN_LONG turns of a 2-instruction loop, SPIN_SHORT, SPIN_LONG,
 *        stack high-water bytes, heap bytes, stack region bytes, calls of the trimmed DAQP (mcu/daqp_trim.c)]
 *
 * SysTick counts the processor clock (down, 24 bits); under -icount shift=0 QEMU's virtual clock moves
 * 1 ns per instruction, so ticks are instructions times a constant: the two spins calibrate it (see
 * dkmpc.export.mcu.instructions).
 */
#include <stdint.h>
#include <string.h>

#include "dkmpc_controller.h"
#include "mcu_support.h"

#define DK_MAGIC 0x434D4B44 /* "DKMC" */
#define DK_VERSION 1
#define SPIN_SHORT 20000u
#define SPIN_LONG 120000u
#define PAINT 0xA5A5A5A5u
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define ROW (12 + (DKMPC_H + 1) * 12)

extern uint32_t _sstack, _estack;
extern int dk_daqp_trimmed_calls;
static dkmpc_t controller;
static float row[ROW];

static int sh_open(const char *name, int mode) {
    uint32_t a[3] = {(uint32_t)name, (uint32_t)mode, (uint32_t)strlen(name)};
    return dk_semihost(0x01, a);
}
/* 0 when all len bytes moved */
static int sh_io(int op, int handle, void *buf, uint32_t len) {
    uint32_t a[3] = {(uint32_t)handle, (uint32_t)buf, len};
    return dk_semihost(op, a);
}
#define sh_read(h, b, n) sh_io(0x06, h, b, n)
#define sh_write(h, b, n) sh_io(0x05, h, (void *)(b), n)

/* paint the stack below this frame (the deepest any later call reaches is where the paint stops) */
static __attribute__((noinline)) void paint_stack(void) {
    uint32_t sp, *p;
    __asm volatile("mov %0, sp" : "=r"(sp));
    for (p = &_sstack; p < (uint32_t *)(sp - 64u); p++) *p = PAINT;
}

static uint32_t stack_high_water(void) {
    uint32_t *p = &_sstack;
    while (p < &_estack && *p == PAINT) p++;
    return (uint32_t)((char *)&_estack - (char *)p);
}

static inline uint32_t ticks(void) { return SYST_CVR; }
static uint32_t elapsed(uint32_t t0, uint32_t t1) { return (t0 - t1) & 0xFFFFFFu; }

static __attribute__((noinline)) void spin(uint32_t n) {
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n)::"cc");
}

int main(void) {
    int32_t head[4], out_head[4];
    uint32_t tail[9], t0, t1;
    int in, out, k, flag;
    paint_stack();
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enabled, processor clock, no interrupt */
    in = sh_open("dkmpc_mcu_in.bin", 1);
    out = sh_open("dkmpc_mcu_out.bin", 5);
    if (in < 0 || out < 0) return 2;
    if (sh_read(in, head, sizeof head) != 0 || head[0] != DK_MAGIC || head[1] != DK_VERSION || head[3] != DKMPC_H)
        return 3;
    flag = dkmpc_init(&controller);
    out_head[0] = DK_MAGIC;
    out_head[1] = DK_VERSION;
    out_head[2] = flag;
    out_head[3] = (int32_t)sizeof(dkmpc_t);
    sh_write(out, out_head, sizeof out_head);
    if (flag < 0) return 4;
    for (k = 0; k < head[2]; k++) {
        float u[4];
        int32_t rec[3];
        if (sh_read(in, row, sizeof row) != 0) return 5;
        t0 = ticks();
        rec[0] = dkmpc_step(&controller, row, row + 12, u);
        t1 = ticks();
        rec[1] = controller.qp_iterations;
        rec[2] = (int32_t)elapsed(t0, t1);
        sh_write(out, u, sizeof u);
        sh_write(out, rec, sizeof rec);
    }
    t0 = ticks();
    t1 = ticks();
    tail[0] = elapsed(t0, t1);
    t0 = ticks();
    spin(SPIN_SHORT);
    t1 = ticks();
    tail[1] = elapsed(t0, t1);
    t0 = ticks();
    spin(SPIN_LONG);
    t1 = ticks();
    tail[2] = elapsed(t0, t1);
    tail[3] = SPIN_SHORT;
    tail[4] = SPIN_LONG;
    tail[5] = stack_high_water();
    tail[6] = (uint32_t)dk_heap_bytes();
    tail[7] = (uint32_t)((char *)&_estack - (char *)&_sstack);
    tail[8] = (uint32_t)dk_daqp_trimmed_calls;
    sh_write(out, tail, sizeof tail);
    sh_io(0x02, in, 0, 0);
    sh_io(0x02, out, 0, 0);
    return 0;
}
