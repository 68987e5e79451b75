/*
 * Replays recorded steps through the exported controller and times each step (`dkmpc export --verify`
 * loads it through ctypes). Built with -Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc, it also counts
 * the heap allocations made while the steps run (the controller makes none).
 */
#define _POSIX_C_SOURCE 199309L
#include <stddef.h>
#include <time.h>

#include "dkmpc_controller.h"

void *__real_malloc(size_t size);
void *__real_calloc(size_t n, size_t size);
void *__real_realloc(void *p, size_t size);
static long allocations = 0;
void *__wrap_malloc(size_t size) {
    allocations++;
    return __real_malloc(size);
}
void *__wrap_calloc(size_t n, size_t size) {
    allocations++;
    return __real_calloc(n, size);
}
void *__wrap_realloc(void *p, size_t size) {
    allocations++;
    return __real_realloc(p, size);
}

static dkmpc_t controller;

/*
 * n steps: xs (n x 12), refs (n x (H+1) x 12) -> us (n x 4), status (n), times_s (n, wall clock),
 * cpu_s (n, the thread's CPU time: without the time other processes took), iterations (n).
 * counts (n, or NULL: no obstacles): the spheres of each step, their centres in centers (n x (H+1) x S x 3,
 * each step's first (H+1) x m x 3 entries used) and radii in radii (n x S), S = DKMPC_KO_SLOTS (at least 1).
 * step_allocations: heap allocations during the steps. Returns 0, dkmpc_init's negative flag, or
 * DKMPC_ERR_OBSTACLES (more spheres than slots).
 */
int dkmpc_replay(int n, const double *xs, const double *refs, const int *counts, const double *centers,
                 const double *radii, double *us, int *status, double *times_s, double *cpu_s, int *iterations,
                 long *step_allocations) {
    struct timespec t0, t1, c0, c1;
    const long slots = DKMPC_KO_SLOTS > 0 ? DKMPC_KO_SLOTS : 1;
    long before;
    int k, flag = dkmpc_init(&controller);
    if (flag < 0) return flag;
    before = allocations;
    for (k = 0; k < n; k++) {
        const double *x = xs + 12L * k, *ref = refs + 12L * (DKMPC_H + 1) * k;
        int m = counts == NULL ? 0 : counts[k];
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c0);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        if (m > 0)
            status[k] = dkmpc_step_obstacles(&controller, x, ref, m, centers + 3L * (DKMPC_H + 1) * slots * k,
                                             radii + slots * k, us + 4L * k);
        else
            status[k] = dkmpc_step(&controller, x, ref, us + 4L * k);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c1);
        if (status[k] < 0) {
            dkmpc_free(&controller);
            return status[k];
        }
        times_s[k] = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
        cpu_s[k] = (double)(c1.tv_sec - c0.tv_sec) + 1e-9 * (double)(c1.tv_nsec - c0.tv_nsec);
        iterations[k] = controller.qp_iterations;
    }
    *step_allocations = allocations - before;
    dkmpc_free(&controller);
    return 0;
}
