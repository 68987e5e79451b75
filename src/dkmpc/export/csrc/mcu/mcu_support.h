/* What the STM32F405 start code (startup.c) gives the replay harness (mcu_main.c). */
#ifndef DKMPC_MCU_SUPPORT_H
#define DKMPC_MCU_SUPPORT_H

/* One ARM semihosting call (op in r0, arg in r1); returns r0. */
int dk_semihost(int op, const void *arg);
/* End the program with an exit status (QEMU exits with it). */
void dk_exit(int status);
/* Bytes the heap has grown by (newlib's malloc through _sbrk). */
unsigned long dk_heap_bytes(void);

#endif
