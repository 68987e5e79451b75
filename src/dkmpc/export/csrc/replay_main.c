/*
 * Replays recorded steps through the exported controller from a file and writes the commands to another:
 * a program for the target itself (a cross build run on the board, or under an emulator), where the
 * ctypes replay of `dkmpc export --verify` cannot load the library. `make replay_main`; then
 *
 *     ./replay_main steps.bin commands.bin
 *
 * steps.bin (written by dkmpc.export.verify.write_replay_steps), little-endian: int32 n, int32 horizon,
 * int32 slots, then per step: 12 doubles (the state), (H+1) x 12 doubles (the window), int32 m (spheres),
 * (H+1) x slots x 3 doubles (centres, the first (H+1) x m x 3 used) and slots doubles (radii).
 * commands.bin: per step 4 doubles (the command) and an int32 (the status). Exit status 0, 1 for a file
 * that cannot be read or written or is of another horizon, 2 when the controller's set-up fails.
 */
#include <stdio.h>
#include <stdlib.h>

#include "dkmpc_controller.h"

static dkmpc_t controller;

static int read_all(FILE *f, void *dst, size_t size, size_t count) { return fread(dst, size, count, f) == count; }

int main(int argc, char **argv) {
    FILE *in, *out;
    int head[3], k, status = 0;
    double x[12], ref[(DKMPC_H + 1) * 12], u[4], *centers, *radii;
    if (argc != 3) {
        fprintf(stderr, "usage: %s steps.bin commands.bin\n", argv[0]);
        return 1;
    }
    in = fopen(argv[1], "rb");
    out = fopen(argv[2], "wb");
    if (in == NULL || out == NULL || !read_all(in, head, sizeof(int), 3) || head[1] != DKMPC_H || head[2] < 1) {
        fprintf(stderr, "%s: cannot read the steps of a horizon-%d controller\n", argv[1], DKMPC_H);
        return 1;
    }
    centers = malloc(sizeof(double) * (size_t)(DKMPC_H + 1) * (size_t)head[2] * 3);
    radii = malloc(sizeof(double) * (size_t)head[2]);
    if (centers == NULL || radii == NULL || dkmpc_init(&controller) < 0) return 2;
    for (k = 0; k < head[0]; k++) {
        int m;
        if (!read_all(in, x, sizeof(double), 12) || !read_all(in, ref, sizeof(double), (DKMPC_H + 1) * 12) ||
            !read_all(in, &m, sizeof(int), 1) ||
            !read_all(in, centers, sizeof(double), (size_t)(DKMPC_H + 1) * (size_t)head[2] * 3) ||
            !read_all(in, radii, sizeof(double), (size_t)head[2])) {
            fprintf(stderr, "%s: step %d is cut short\n", argv[1], k);
            return 1;
        }
        status = m > 0 ? dkmpc_step_obstacles(&controller, x, ref, m, centers, radii, u)
                       : dkmpc_step(&controller, x, ref, u);
        if (fwrite(u, sizeof(double), 4, out) != 4 || fwrite(&status, sizeof(int), 1, out) != 1) return 1;
    }
    dkmpc_free(&controller);
    free(centers);
    free(radii);
    return fclose(out) == 0 ? 0 : 1;
}
