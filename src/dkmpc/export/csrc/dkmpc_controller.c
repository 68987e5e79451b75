/*
 * DK-MPC step in C99 (see dkmpc_controller.h). The numbers (weights, scaling, the condensed QP)
 * are in dkmpc_data.c, their sizes and switches in dkmpc_params.h, both written by `dkmpc export`.
 *
 * The step follows the Python pilot (dkmpc.control.dkmpc.latent_mpc, its step data dkmpc.control.dkmpc.step_data):
 *   1. the model state: the measurement, then the observer's rotor speeds (rotor-state model);
 *   2. the reference governor pulls each window row into a funnel around the vehicle;
 *   3. the heading frame of the current state: the state, the last reference row (encoded) and the
 *      stage rows (rotated into v; the translation enters through three columns of K and M);
 *   4. the encoder lifts the two rows: z = [s_sc, thrust observables, mlp(s_sc, sin, cos)] - z_offset;
 *   5. U = K v, the unconstrained minimiser (K and M keep only the entries of v they read, dk_vcols);
 *      if it keeps the input bounds and every soft limit on the
 *      predicted states, it is the QP's solution; else DAQP solves the QP with f = M v and the
 *      limit rows' bounds b0 - E z0 (its working set kept from the solve before);
 *   6. a failed solve flies the shifted previous plan, then hover; the command is clipped to the
 *      bounds, and the observer steps towards it.
 */
#include "dkmpc_controller.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "api.h"
#include "utils.h"

/* libm in the precision of dk_real (float under DAQP_SINGLE_PRECISION: no silent promotion to double) */
#ifdef DAQP_SINGLE_PRECISION
#define dk_sin sinf
#define dk_cos cosf
#define dk_sqrt sqrtf
#define dk_fabs fabsf
#define dk_tanh tanhf
#define dk_expm1 expm1f
#define dk_atan2 atan2f
#define dk_asin asinf
#define dk_hypot hypotf
#else
#define dk_sin sin
#define dk_cos cos
#define dk_sqrt sqrt
#define dk_fabs fabs
#define dk_tanh tanh
#define dk_expm1 expm1
#define dk_atan2 atan2
#define dk_asin asin
#define dk_hypot hypot
#endif

#define NP (DKMPC_N + DKMPC_NU + DKMPC_NDIST) /* columns of the prediction rows: [z0, U, d] */

#if DKMPC_NLAYERS > 1
#if DKMPC_ACT == 0 && !defined(DAQP_SINGLE_PRECISION)
/*
 * tanh of n values in place, in a loop the compiler vectorises (no calls, no branches):
 * tanh a = sign(a) (1 - e) / (1 + e) with e = exp(-2 |a|), |a| clamped to 20 (tanh 20 = 1 in double).
 * exp y = 2^k exp(r): k the nearest integer to y / ln 2 (the round-to-nearest of adding 1.5 2^52),
 * r = y - k ln 2 in two parts (|r| <= ln 2 / 2), exp r by its Taylor series to r^13 (truncation below
 * 1e-17 relative), 2^k built from its exponent bits. The absolute error of a value is a few 1e-16.
 */
static void activate(double *restrict g, int n) {
    const double shifter = 6755399441055744.0; /* 1.5 2^52 */
    const double log2e = 1.4426950408889634, ln2_hi = 0.6931471803691238, ln2_lo = 1.9082149292705877e-10;
    uint64_t shifter_bits;
    int i;
    memcpy(&shifter_bits, &shifter, sizeof shifter_bits);
    for (i = 0; i < n; i++) {
        double a = g[i], m = a < 0.0 ? -a : a, y, kd, t, r, p, e, two_k;
        uint64_t bits;
        m = m < 20.0 ? m : 20.0;
        y = -2.0 * m;
        t = y * log2e + shifter;
        kd = t - shifter;
        r = (y - kd * ln2_hi) - kd * ln2_lo;
        p = 1.0 / 6227020800.0;
        p = p * r + 1.0 / 479001600.0;
        p = p * r + 1.0 / 39916800.0;
        p = p * r + 1.0 / 3628800.0;
        p = p * r + 1.0 / 362880.0;
        p = p * r + 1.0 / 40320.0;
        p = p * r + 1.0 / 5040.0;
        p = p * r + 1.0 / 720.0;
        p = p * r + 1.0 / 120.0;
        p = p * r + 1.0 / 24.0;
        p = p * r + 1.0 / 6.0;
        p = p * r + 0.5;
        p = p * r + 1.0;
        p = p * r + 1.0;
        memcpy(&bits, &t, sizeof bits);
        bits = (bits - shifter_bits + 1023u) << 52;
        memcpy(&two_k, &bits, sizeof two_k);
        e = p * two_k;
        t = (1.0 - e) / (1.0 + e);
        g[i] = a < 0.0 ? -t : t;
    }
}
#elif DKMPC_ACT == 0
/*
 * The single-precision twin of the tanh above (dk_real is float: DAQP_SINGLE_PRECISION): the same steps in
 * float, k from adding 1.5 2^23, 2^k from the float exponent bits, exp r by its Taylor series to r^7
 * (truncation below 1e-8 relative at |r| <= ln 2 / 2). The absolute error of a value is a few 1e-7.
 */
static void activate(float *restrict g, int n) {
    const float shifter = 12582912.0f; /* 1.5 2^23 */
    const float log2e = 1.44269504f, ln2_hi = 0.693145752f, ln2_lo = 1.42860677e-6f;
    uint32_t shifter_bits;
    int i;
    memcpy(&shifter_bits, &shifter, sizeof shifter_bits);
    for (i = 0; i < n; i++) {
        float a = g[i], m = a < 0.0f ? -a : a, y, kd, t, r, p, e, two_k;
        uint32_t bits;
        m = m < 20.0f ? m : 20.0f;
        y = -2.0f * m;
        t = y * log2e + shifter;
        kd = t - shifter;
        r = (y - kd * ln2_hi) - kd * ln2_lo;
        p = 1.0f / 5040.0f;
        p = p * r + 1.0f / 720.0f;
        p = p * r + 1.0f / 120.0f;
        p = p * r + 1.0f / 24.0f;
        p = p * r + 1.0f / 6.0f;
        p = p * r + 0.5f;
        p = p * r + 1.0f;
        p = p * r + 1.0f;
        memcpy(&bits, &t, sizeof bits);
        bits = (bits - shifter_bits + 127u) << 23;
        memcpy(&two_k, &bits, sizeof two_k);
        e = p * two_k;
        t = (1.0f - e) / (1.0f + e);
        g[i] = a < 0.0f ? -t : t;
    }
}
#else
static dk_real activation(dk_real a) {
#if DKMPC_ACT == 1
    return a > 0.0 ? a : 0.0;
#elif DKMPC_ACT == 2
    return a > 0.0 ? a : dk_expm1(a);
#else
    return 0.5 * a * (1.0 + dk_tanh(0.7978845608028654 * (a + 0.044715 * a * a * a)));
#endif
}

/* the activation of n values in place */
static void activate(dk_real *g, int n) {
    int i;
    for (i = 0; i < n; i++) g[i] = activation(g[i]);
}
#endif
#endif

/*
 * y (rows) = A x, with A stored column by column (At: cols x rows, row-major, that is A's transpose), for
 * an A whose columns are zero above a row: from[g] is the first row of the four columns 4g .. 4g + 3 (the
 * last group: the columns left) that is not zero in any of them, so the pass over those columns starts
 * there (the rows of a state-box prediction come stage by stage, and an input reaches only the stages
 * after its own). y accumulates x[j] times column j, in order of j, four columns per pass over y.
 */
static void matvec_from_t(const dk_real *restrict At, const dk_real *restrict x, int rows, int cols,
                          const int *restrict from, dk_real *restrict y) {
    int i, j, g = 0;
    for (i = 0; i < rows; i++) y[i] = 0.0;
    for (j = 0; j + 4 <= cols; j += 4, g++) {
        const dk_real a0 = x[j], a1 = x[j + 1], a2 = x[j + 2], a3 = x[j + 3];
        const dk_real *c0 = At + (long)j * rows, *c1 = c0 + rows, *c2 = c1 + rows, *c3 = c2 + rows;
        for (i = from[g]; i < rows; i++) y[i] = y[i] + a0 * c0[i] + a1 * c1[i] + a2 * c2[i] + a3 * c3[i];
    }
    for (; j < cols; j++) {
        const dk_real a = x[j], *c0 = At + (long)j * rows;
        for (i = from[g]; i < rows; i++) y[i] += a * c0[i];
    }
}

/*
 * Panels: the large products (K v, M v, the encoder's layers) read their matrix as panels of up to DK_PB
 * blocks of 8 rows (the rows padded with zeros to a multiple of 8); a panel of nb blocks holds its columns
 * one after the other, nb * 8 numbers each (dkmpc.export.c_export.panels writes them). Each row of a panel
 * is summed in a register over all the columns (even and odd columns apart, added last: twice the
 * independent sums), and the panel is read once, in order, in runs of 64 bytes.
 * The width of the vectors is chosen for the target the compiler builds for (its predefined macros):
 * with AVX-512 a block is one vector of GCC's or Clang's vector extension (8 doubles, one register); with
 * AVX2 (and no AVX-512) two vectors of 4, each row summed over all the columns in one chain (the even/odd
 * split would need 16 registers at 4 blocks, all AVX2 has: spilled, the step ran 9x slower than the plain
 * loops); on 32-bit ARM with a single-precision FPU in a float build (DAQP_SINGLE_PRECISION: the Cortex-M4F
 * target), each block of 8 rows in registers with one load instruction per column; elsewhere, or with
 * -DDKMPC_PORTABLE, plain loops that the compiler vectorises itself.
 */
#define DK_PB 4 /* blocks per panel (matvec_p and matvec2_p name the counts 1 to 4) */
#if (defined(__GNUC__) || defined(__clang__)) && defined(__AVX512F__) && !defined(DKMPC_PORTABLE) && \
    !defined(DAQP_SINGLE_PRECISION)
typedef double dk_v8 __attribute__((vector_size(64), aligned(8)));
#define DK_INLINE static inline __attribute__((always_inline))
#define DK_SPLAT(s) {(s), (s), (s), (s), (s), (s), (s), (s)} /* explicit: no scalar-vector mixing */

/* y (nb * 8) = the panel P (cols columns of nb blocks) times x */
DK_INLINE void panel1(const dk_real *restrict P, const dk_real *restrict x, int cols, int nb, dk_real *restrict y) {
    const dk_v8 zero = DK_SPLAT(0.0), *c = (const dk_v8 *)P;
    dk_v8 a[DK_PB], b[DK_PB];
    int j, k;
    for (k = 0; k < nb; k++) a[k] = b[k] = zero;
    for (j = 0; j + 2 <= cols; j += 2, c += 2 * nb) {
        const dk_v8 u = DK_SPLAT(x[j]), w = DK_SPLAT(x[j + 1]);
        for (k = 0; k < nb; k++) {
            a[k] += u * c[k];
            b[k] += w * c[nb + k];
        }
    }
    if (j < cols) {
        const dk_v8 u = DK_SPLAT(x[j]);
        for (k = 0; k < nb; k++) a[k] += u * c[k];
    }
    for (k = 0; k < nb; k++) {
        a[k] += b[k];
        memcpy(y + 8 * k, &a[k], sizeof a[k]);
    }
}

/* y0 = P x0 and y1 = P x1 (nb * 8 each), in one pass over the panel */
DK_INLINE void panel2(const dk_real *restrict P, const dk_real *restrict x0, const dk_real *restrict x1, int cols,
                      int nb, dk_real *restrict y0, dk_real *restrict y1) {
    const dk_v8 zero = DK_SPLAT(0.0), *c = (const dk_v8 *)P;
    dk_v8 a[DK_PB], b[DK_PB];
    int j, k;
    for (k = 0; k < nb; k++) a[k] = b[k] = zero;
    for (j = 0; j < cols; j++, c += nb) {
        const dk_v8 u = DK_SPLAT(x0[j]), w = DK_SPLAT(x1[j]);
        for (k = 0; k < nb; k++) {
            a[k] += u * c[k];
            b[k] += w * c[k];
        }
    }
    for (k = 0; k < nb; k++) {
        memcpy(y0 + 8 * k, &a[k], sizeof a[k]);
        memcpy(y1 + 8 * k, &b[k], sizeof b[k]);
    }
}
#elif (defined(__GNUC__) || defined(__clang__)) && defined(__AVX2__) && !defined(DKMPC_PORTABLE) && \
    !defined(DAQP_SINGLE_PRECISION)
typedef double dk_v4 __attribute__((vector_size(32), aligned(8)));
#define DK_INLINE static inline __attribute__((always_inline))
#define DK_SPLAT4(s) {(s), (s), (s), (s)}

/* y (nb * 8) = the panel P (cols columns of nb blocks) times x: 2 nb accumulators of 4 rows */
DK_INLINE void panel1(const dk_real *restrict P, const dk_real *restrict x, int cols, int nb, dk_real *restrict y) {
    const dk_v4 zero = DK_SPLAT4(0.0), *c = (const dk_v4 *)P;
    dk_v4 a[2 * DK_PB];
    int j, k, n = 2 * nb;
    for (k = 0; k < n; k++) a[k] = zero;
    for (j = 0; j < cols; j++, c += n) {
        const dk_v4 u = DK_SPLAT4(x[j]);
        for (k = 0; k < n; k++) a[k] += u * c[k];
    }
    for (k = 0; k < n; k++) memcpy(y + 4 * k, &a[k], sizeof a[k]);
}

/* y0 = P x0 and y1 = P x1: two passes (both in one would need 4 nb accumulators) */
DK_INLINE void panel2(const dk_real *restrict P, const dk_real *restrict x0, const dk_real *restrict x1, int cols,
                      int nb, dk_real *restrict y0, dk_real *restrict y1) {
    panel1(P, x0, cols, nb, y0);
    panel1(P, x1, cols, nb, y1);
}
#elif defined(DAQP_SINGLE_PRECISION) && defined(__arm__) && defined(__ARM_FP) && (__ARM_FP & 4) && \
    defined(__GNUC__) && !defined(DKMPC_PORTABLE)
/*
 * 32-bit ARM with a single-precision FPU (the Cortex-M4F of `dkmpc export --target cortex-m4f`: 32 float
 * registers, one instruction at a time, no vectors). Each block of 8 rows is summed over all the columns in
 * 8 registers (16 for two inputs), and a column's 8 weights come in one VLDMIA into s24-s31 (GCC would load
 * them one by one): a weight costs an eighth of a load and its multiply-add.
 */
#define DK_INLINE static inline __attribute__((always_inline))
#define DK_W8                                                                                              \
    register float w0 __asm("s24"), w1 __asm("s25"), w2 __asm("s26"), w3 __asm("s27"), w4 __asm("s28"), \
        w5 __asm("s29"), w6 __asm("s30"), w7 __asm("s31")
/* w0 .. w7 = the 8 floats at c; c moves on by 8 */
#define DK_LOAD8(c)                                                                                          \
    __asm volatile("vldmia %8!, {s24-s31}"                                                                \
                   : "=t"(w0), "=t"(w1), "=t"(w2), "=t"(w3), "=t"(w4), "=t"(w5), "=t"(w6), "=t"(w7), "+r"(c) \
                   :                                                                                      \
                   : "memory")
#define DK_ACC8(a) float a##0 = 0.0f, a##1 = 0.0f, a##2 = 0.0f, a##3 = 0.0f, a##4 = 0.0f, a##5 = 0.0f, a##6 = 0.0f, a##7 = 0.0f
#define DK_FMA8(a, s) \
    do {              \
        a##0 += s * w0; \
        a##1 += s * w1; \
        a##2 += s * w2; \
        a##3 += s * w3; \
        a##4 += s * w4; \
        a##5 += s * w5; \
        a##6 += s * w6; \
        a##7 += s * w7; \
    } while (0)
#define DK_STORE8(y, a) \
    do {                \
        (y)[0] = a##0;  \
        (y)[1] = a##1;  \
        (y)[2] = a##2;  \
        (y)[3] = a##3;  \
        (y)[4] = a##4;  \
        (y)[5] = a##5;  \
        (y)[6] = a##6;  \
        (y)[7] = a##7;  \
    } while (0)

/* y (nb * 8) = the panel P (cols columns of nb blocks) times x, block by block */
DK_INLINE void panel1(const float *restrict P, const float *restrict x, int cols, int nb, float *restrict y) {
    int j, k;
    for (k = 0; k < nb; k++) {
        const float *c = P + 8 * k;
        DK_ACC8(a);
        DK_W8;
        for (j = 0; j < cols; j++, c += 8 * (nb - 1)) {
            const float u = x[j];
            DK_LOAD8(c);
            DK_FMA8(a, u);
        }
        DK_STORE8(y + 8 * k, a);
    }
}

/* y0 = P x0 and y1 = P x1 (nb * 8 each), each weight loaded once for both */
DK_INLINE void panel2(const float *restrict P, const float *restrict x0, const float *restrict x1, int cols,
                      int nb, float *restrict y0, float *restrict y1) {
    int j, k;
    for (k = 0; k < nb; k++) {
        const float *c = P + 8 * k;
        DK_ACC8(a);
        DK_ACC8(b);
        DK_W8;
        for (j = 0; j < cols; j++, c += 8 * (nb - 1)) {
            const float u = x0[j], v = x1[j];
            DK_LOAD8(c);
            DK_FMA8(a, u);
            DK_FMA8(b, v);
        }
        DK_STORE8(y0 + 8 * k, a);
        DK_STORE8(y1 + 8 * k, b);
    }
}
#else
#define DK_INLINE static
DK_INLINE void panel1(const dk_real *restrict P, const dk_real *restrict x, int cols, int nb, dk_real *restrict y) {
    dk_real a[8 * DK_PB], b[8 * DK_PB];
    int i, j, n = 8 * nb;
    for (i = 0; i < n; i++) a[i] = b[i] = 0.0;
    for (j = 0; j + 2 <= cols; j += 2, P += 2 * n) {
        const dk_real u = x[j], w = x[j + 1];
        for (i = 0; i < n; i++) {
            a[i] += u * P[i];
            b[i] += w * P[n + i];
        }
    }
    if (j < cols)
        for (i = 0; i < n; i++) a[i] += x[j] * P[i];
    for (i = 0; i < n; i++) y[i] = a[i] + b[i];
}

DK_INLINE void panel2(const dk_real *restrict P, const dk_real *restrict x0, const dk_real *restrict x1, int cols,
                      int nb, dk_real *restrict y0, dk_real *restrict y1) {
    int i, j, n = 8 * nb;
    for (i = 0; i < n; i++) y0[i] = y1[i] = 0.0;
    for (j = 0; j < cols; j++, P += n) {
        const dk_real u = x0[j], w = x1[j];
        for (i = 0; i < n; i++) {
            y0[i] += u * P[i];
            y1[i] += w * P[i];
        }
    }
}
#endif

/* the rows of A in the panel of nb blocks from block p (the last panel's padding left out) */
static int panel_rows(int rows, int p, int nb) { return rows - 8 * p < 8 * nb ? rows - 8 * p : 8 * nb; }

/* y (rows) = A x, A (rows x cols) as panels; the block counts as constants, so each sum stays in registers */
static void matvec_p(const dk_real *restrict P, const dk_real *restrict x, int rows, int cols, dk_real *restrict y) {
    dk_real t[8 * DK_PB];
    int p, nb, nvec = (rows + 7) / 8;
    for (p = 0; p < nvec; p += nb, P += (long)cols * nb * 8) {
        nb = nvec - p < DK_PB ? nvec - p : DK_PB;
        switch (nb) {
        case 4: panel1(P, x, cols, 4, t); break;
        case 3: panel1(P, x, cols, 3, t); break;
        case 2: panel1(P, x, cols, 2, t); break;
        default: panel1(P, x, cols, 1, t);
        }
        memcpy(y + 8 * p, t, sizeof(dk_real) * (size_t)panel_rows(rows, p, nb));
    }
}

/* y0 = A x0 and y1 = A x1, A as panels, in one pass over A */
static void matvec2_p(const dk_real *restrict P, const dk_real *restrict x0, const dk_real *restrict x1, int rows,
                      int cols, dk_real *restrict y0, dk_real *restrict y1) {
    dk_real t0[8 * DK_PB], t1[8 * DK_PB];
    int p, nb, n, nvec = (rows + 7) / 8;
    for (p = 0; p < nvec; p += nb, P += (long)cols * nb * 8) {
        nb = nvec - p < DK_PB ? nvec - p : DK_PB;
        switch (nb) {
        case 4: panel2(P, x0, x1, cols, 4, t0, t1); break;
        case 3: panel2(P, x0, x1, cols, 3, t0, t1); break;
        case 2: panel2(P, x0, x1, cols, 2, t0, t1); break;
        default: panel2(P, x0, x1, cols, 1, t0, t1);
        }
        n = panel_rows(rows, p, nb);
        memcpy(y0 + 8 * p, t0, sizeof(dk_real) * (size_t)n);
        memcpy(y1 + 8 * p, t1, sizeof(dk_real) * (size_t)n);
    }
}

#if DKMPC_THRUST
/* The 12 thrust observables of a 16-state s (dkmpc.koopman.numpy_model.thrust_terms); sn, cs: attitude_trig */
static void thrust_observables(const dk_real *s, const dk_real *sn, const dk_real *cs, dk_real *out) {
    dk_real sr = sn[0], sp = sn[1], sy = sn[2];
    dk_real cr = cs[0], cp = cs[1], cy = cs[2];
    dk_real p = s[9], q = s[10], r = s[11];
    dk_real t = 0.25 * (s[12] * s[12] + s[13] * s[13] + s[14] * s[14] + s[15] * s[15]) / DKMPC_THRUST_W2;
    dk_real e3[3], e1[3], e2[3], kt = DKMPC_ROT2 * t, pq2 = p * p + q * q;
    int i;
    e3[0] = cy * sp * cr + sy * sr;
    e3[1] = sy * sp * cr - cy * sr;
    e3[2] = cp * cr;
    e1[0] = cy * cp;
    e1[1] = sy * cp;
    e1[2] = -sp;
    e2[0] = cy * sp * sr - sy * cr;
    e2[1] = sy * sp * sr + cy * cr;
    e2[2] = cp * sr;
    for (i = 0; i < 3; i++) {
        out[i] = e3[i] * t;
        out[3 + i] = e1[i] * (t * q);
        out[6 + i] = e2[i] * (t * p);
        out[9 + i] = kt * (r * (p * e1[i] + q * e2[i]) - pq2 * e3[i]);
    }
}
#endif

#if DKMPC_THRUST || DKMPC_NTRIG > 0
/* sin and cos of the attitude s[3..5] (roll, pitch, yaw), computed once for the encoder input and the thrust */
static void attitude_trig(const dk_real *s, dk_real *sn, dk_real *cs) {
    int i;
    for (i = 0; i < 3; i++) {
        sn[i] = dk_sin(s[3 + i]);
        cs[i] = dk_cos(s[3 + i]);
    }
}
#endif

/* the encoder input [s_sc, sin(s[trig]), cos(s[trig])] of the model state s (sn, cs: attitude_trig) */
static void encoder_input(const dk_real *s, const dk_real *sn, const dk_real *cs, dk_real *h) {
    int i;
    for (i = 0; i < DKMPC_DS; i++) h[i] = (s[i] - dk_s_center[i]) / dk_s_half[i];
#if DKMPC_NTRIG > 0
    for (i = 0; i < DKMPC_NTRIG; i++) {
        int k = dk_trig[i], att = k >= 3 && k <= 5;
        h[DKMPC_DS + i] = att ? sn[k - 3] : dk_sin(s[k]);
        h[DKMPC_DS + DKMPC_NTRIG + i] = att ? cs[k - 3] : dk_cos(s[k]);
    }
#else
    (void)sn;
    (void)cs;
#endif
}

/* z = [s_sc, thrust observables, mlp] - z_offset (or mlp - z_offset) from the MLP's output h */
static void latent(const dk_real *s, const dk_real *sn, const dk_real *cs, const dk_real *h, dk_real *z) {
    int i;
#if DKMPC_STATE_INCLUSIVE
    int k = 0;
    for (i = 0; i < DKMPC_DS; i++) z[k++] = (s[i] - dk_s_center[i]) / dk_s_half[i];
#if DKMPC_THRUST
    thrust_observables(s, sn, cs, z + k);
    k += 12;
#else
    (void)sn;
    (void)cs;
#endif
    for (i = 0; k < DKMPC_N; i++) z[k++] = h[i];
#else
    (void)sn;
    (void)cs;
    for (i = 0; i < DKMPC_N; i++) z[i] = h[i];
#endif
    for (i = 0; i < DKMPC_N; i++) z[i] -= dk_z_offset[i];
}

/*
 * One layer of the encoder on both rows: y = W x + b (W from w_off in dk_enc_w, as panels;
 * b from b_off in dk_enc_b), then the activation where act is 1. DKMPC_ENC_LAYERS (dkmpc_params.h) calls it
 * once per layer with the layer's sizes as constants, so the compiler specialises each call to its sizes.
 */
static inline void enc_layer(const dk_real *x0, const dk_real *x1, int in, int out, int w_off, int b_off, int act,
                             dk_real *y0, dk_real *y1) {
    int i;
    matvec2_p(dk_enc_w + w_off, x0, x1, out, in, y0, y1);
    for (i = 0; i < out; i++) {
        y0[i] += dk_enc_b[b_off + i];
        y1[i] += dk_enc_b[b_off + i];
    }
#if DKMPC_NLAYERS > 1
    if (act) {
        activate(y0, out);
        activate(y1, out);
    }
#else
    (void)act;
#endif
}

/* layer l reads the buffers of its parity and writes the others' (c->h0 are the input's) */
#define DK_BUF_IN(l) ((l) % 2 ? c->h1 : c->h0)
#define DK_BUF_OUT(l) ((l) % 2 ? c->h0 : c->h1)
#define DK_LAYER(l, in, out, w_off, b_off, act) \
    enc_layer(DK_BUF_IN(l)[0], DK_BUF_IN(l)[1], in, out, w_off, b_off, act, DK_BUF_OUT(l)[0], DK_BUF_OUT(l)[1]);

/* z0, z1 (N) of the model states s0, s1 (DS, in the model's frame): both rows in one pass over the weights */
static void encode2(dkmpc_t *c, const dk_real *s0, const dk_real *s1, dk_real *z0, dk_real *z1) {
    dk_real sn[2][3] = {{0.0}}, cs[2][3] = {{0.0}};
#if DKMPC_THRUST || DKMPC_NTRIG > 0
    attitude_trig(s0, sn[0], cs[0]);
    attitude_trig(s1, sn[1], cs[1]);
#endif
    encoder_input(s0, sn[0], cs[0], c->h0[0]);
    encoder_input(s1, sn[1], cs[1], c->h0[1]);
    DKMPC_ENC_LAYERS(DK_LAYER)
    latent(s0, sn[0], cs[0], DK_BUF_IN(DKMPC_NLAYERS)[0], z0);
    latent(s1, sn[1], cs[1], DK_BUF_IN(DKMPC_NLAYERS)[1], z1);
}

static void governor(dkmpc_t *c, const dk_real *s, const dk_real *ref) {
    int k, i;
    memcpy(c->gref, ref, sizeof(dk_real) * (DKMPC_H + 1) * 12);
#if DKMPC_GOVERNOR
    for (k = 0; k <= DKMPC_H; k++) {
        dk_real *r = c->gref + 12 * k, d[3], n2 = 0.0, n, dy;
        for (i = 0; i < 3; i++) {
            d[i] = r[i] - s[i];
            n2 += d[i] * d[i];
        }
        n = dk_sqrt(n2);
        if (n > dk_gov_p[k]) {
            dk_real a = dk_gov_p[k] / n;
            for (i = 0; i < 3; i++) r[i] = s[i] + d[i] * a;
        }
        dy = r[5] - s[5];
        if (dk_fabs(dy) > dk_gov_y[k]) r[5] = s[5] + (dy > dk_gov_y[k] ? dk_gov_y[k] : -dk_gov_y[k]);
    }
#else
    (void)k;
    (void)i;
    (void)s;
#endif
}

/*
 * The pilot around the step, as the Python wrappers fly it (dkmpc.control.offset_free.IntegralAction,
 * dkmpc.control.disturbance.DisturbanceRejection, dkmpc.control.dkmpc.feedforward.ReferenceFeedForward), in
 * that order from the outside in: each a switch of dkmpc_params.h.
 */

/* whether every axis of s is inside the bands around the reference row r0: position (eb) and velocity (vb) */
static int near_row(const dk_real *s, const dk_real *r0, const int *axes, dk_real eb, dk_real vb) {
    int a;
    for (a = 0; a < 3; a++)
        if (axes[a] && !(dk_fabs(s[a] - r0[a]) < eb && dk_fabs(s[6 + a] - r0[6 + a]) < vb)) return 0;
    return 1;
}

/* Integral action: the path-turned integral turns with the reference's velocity, then both integrals move
 * (near the reference, not paused, faded on turns), then the window's positions shift by
 * -k_i ((1 - s) I + s J) into c->wref (dkmpc.control.offset_free). */
#if DKMPC_INTEGRAL
static dk_real clamp_i(dk_real v) { return v > DKMPC_I_LIMIT ? DKMPC_I_LIMIT : (v < -DKMPC_I_LIMIT ? -DKMPC_I_LIMIT : v); }

static void integrate(dk_real *store, const dk_real *s, const dk_real *ref, dk_real kk) {
    int a;
    for (a = 0; a < 3; a++)
        if (dk_i_axes[a]) store[a] = clamp_i(store[a] + kk * (s[a] - ref[a]));
}
#endif

static void integral_window(dkmpc_t *c, const dk_real *s, const dk_real *ref) {
    int k, a;
    memcpy(c->wref, ref, sizeof(dk_real) * (DKMPC_H + 1) * 12);
#if DKMPC_INTEGRAL
    {
        dk_real vx = ref[6], vy = ref[7], wx = ref[12 + 6], wy = ref[12 + 7], vv = vx * vx + vy * vy, shift[3];
        if (DKMPC_I_PATH > 0.0 && vv >= 1e-12) {
            dk_real g = vv / (DKMPC_I_TURN_SPEED * DKMPC_I_TURN_SPEED);
            dk_real ang = dk_atan2(vx * wy - vy * wx, vx * wx + vy * wy) * (g < 1.0 ? g : 1.0);
            if (ang != 0.0) {
                dk_real cs = dk_cos(ang), sn = dk_sin(ang), jx = c->turned[0], jy = c->turned[1];
                c->turned[0] = clamp_i(cs * jx - sn * jy);
                c->turned[1] = clamp_i(sn * jx + cs * jy);
            }
        }
        if (!c->paused && near_row(s, ref, dk_i_axes, DKMPC_I_EBAND, DKMPC_I_VBAND)) {
            dk_real fade = 1.0, kk;
            if (DKMPC_I_W0 > 0.0) {
                dk_real ax = (wx - vx) / DKMPC_DT, ay = (wy - vy) / DKMPC_DT;
                dk_real w = vv > 1e-6 ? dk_fabs(vx * ay - vy * ax) / vv : 0.0;
                fade = 1.0 / (1.0 + (w / DKMPC_I_W0) * (w / DKMPC_I_W0));
            }
            kk = DKMPC_DT * fade;
            integrate(c->integral, s, ref, kk);
            if (DKMPC_I_PATH > 0.0) integrate(c->turned, s, ref, kk);
        }
        for (a = 0; a < 3; a++) shift[a] = -DKMPC_KI * ((1.0 - DKMPC_I_PATH) * c->integral[a] + DKMPC_I_PATH * c->turned[a]);
        for (k = 0; k <= DKMPC_H; k++)
            for (a = 0; a < 3; a++) c->wref[12 * k + a] += shift[a];
    }
#else
    (void)k;
    (void)a;
    (void)s;
#endif
}

/* The disturbance observer: near the (shifted) reference, the estimate moves by rate times the velocity
 * the last plan missed, clamped; the prediction then carries it (c->dist, world frame). */
static void observe(dkmpc_t *c, const dk_real *s) {
#if DKMPC_DISTURBANCE
    static const int all[3] = {1, 1, 1};
    int i;
    if (!c->has_v_next || !near_row(s, c->wref, all, DKMPC_OBS_EBAND, DKMPC_OBS_VBAND)) return;
    for (i = 0; i < 3; i++) {
        dk_real e = s[6 + i] - c->v_next[i], a;
        if (!isfinite(e)) continue;
        a = c->dist[i] + DKMPC_OBS_RATE * e;
        c->dist[i] = a > DKMPC_OBS_MAX ? DKMPC_OBS_MAX : (a < -DKMPC_OBS_MAX ? -DKMPC_OBS_MAX : a);
    }
#else
    (void)c;
    (void)s;
#endif
}

/* The rotor feed-forward: every row's tilt capped at the envelope's (its vertical thrust kept), and the
 * rotor speeds that carry the last row's collective thrust (c->ff_w; the stage cost reads no rotor column). */
static void feedforward(dkmpc_t *c) {
#if DKMPC_FEEDFORWARD
    int k, j;
    dk_real *r, a, ratio, sq;
    for (k = 0; k <= DKMPC_H; k++) {
        dk_real cr, cp, wz;
        r = c->wref + 12 * k;
        cr = dk_cos(r[3]);
        cp = dk_cos(r[4]);
        wz = cp * cr;
        if (wz < DKMPC_FF_COS) {
            dk_real wx = dk_sin(r[4]) * cr, wy = -dk_sin(r[3]), h = dk_hypot(wx, wy), f, n, q;
            f = DKMPC_FF_TAN * (wz > 1e-12 ? wz : 1e-12) / (h > 1e-12 ? h : 1e-12);
            wx *= f;
            wy *= f;
            n = dk_sqrt(wx * wx + wy * wy + wz * wz);
            q = -wy / n;
            r[3] = dk_asin(q > 1.0 ? 1.0 : (q < -1.0 ? -1.0 : q));
            r[4] = dk_atan2(wx / n, wz / n);
        }
    }
    r = c->wref + 12 * DKMPC_H;
    a = (r[8] - r[8 - 12]) / DKMPC_DT; /* a_z at the last row: one-sided */
    ratio = a * (1.0 / DKMPC_G) + 1.0;
    sq = dk_cos(r[3]) * dk_cos(r[4]);
    ratio /= sq > 1e-6 ? sq : 1e-6;
    sq = dk_sqrt(ratio > 0.0 ? ratio : 0.0);
    for (j = 0; j < 4; j++) {
        dk_real w = sq * dk_u_hover[j];
        w = w > dk_u_min[j] ? w : dk_u_min[j];
        c->ff_w[j] = w < dk_u_max[j] ? w : dk_u_max[j];
    }
#else
    int j;
    for (j = 0; j < 4; j++) c->ff_w[j] = dk_u_hover[j];
#endif
}

/* The velocity the plan predicts for the next step (world frame): the prediction's rows of it on zu. */
static void next_velocity(dkmpc_t *c, const dk_real *zu) {
    int i, j;
    dk_real v[3];
    for (i = 0; i < 3; i++) {
        const dk_real *row = dk_pred_v1 + (long)i * NP;
        dk_real acc = dk_pred_v1_off[i];
        for (j = 0; j < NP; j++) acc += row[j] * zu[j];
        v[i] = acc;
    }
#if DKMPC_HEADING_FRAME
    {
        dk_real cs = dk_cos(c->origin[2]), sn = dk_sin(c->origin[2]);
        c->v_next[0] = cs * v[0] - sn * v[1];
        c->v_next[1] = sn * v[0] + cs * v[1];
    }
#else
    c->v_next[0] = v[0];
    c->v_next[1] = v[1];
#endif
    c->v_next[2] = v[2];
}

#if DKMPC_KO_SLOTS > 0
static void keep_out_init(dkmpc_t *c); /* the keep-out's QP data (below, with the keep-out) */
#endif

int dkmpc_init(dkmpc_t *c) {
    int i, flag;
    dk_real t = 0.0;
    memset(c, 0, sizeof(*c));
    for (i = 0; i < DKMPC_NV; i++) {
        c->bu[i] = dk_qp_ub[i];
        c->bl[i] = dk_qp_lb[i];
    }
    for (i = DKMPC_NV; i < DKMPC_NV + DKMPC_M; i++) {
        c->bu[i] = DAQP_INF;
        c->bl[i] = -DAQP_INF;
    }
    c->qp.n = DKMPC_NV;
    c->qp.m = DKMPC_NV + DKMPC_M;
    c->qp.ms = DKMPC_NV;
    c->qp.H = (dk_real *)dk_hess;
    c->qp.f = c->f;
    c->qp.A = DKMPC_M > 0 ? (dk_real *)dk_G : NULL;
    c->qp.bupper = c->bu;
    c->qp.blower = c->bl;
    c->qp.sense = c->sense;
    flag = setup_daqp_main(&c->qp, &c->work, &t, 0);
    if (flag < 0) return flag;
    c->work.settings->iter_limit = DKMPC_ITER_LIMIT;
    c->ready = 1;
#if DKMPC_KO_SLOTS > 0
    keep_out_init(c);
    flag = setup_daqp_main(&c->ko_qp, &c->ko_work, &t, 0);
    if (flag < 0) {
        dkmpc_free(c);
        return flag;
    }
    c->ko_work.settings->iter_limit = DKMPC_ITER_LIMIT;
    c->ko_ready = 1;
#endif
    dkmpc_reset(c);
    return 0;
}

void dkmpc_reset(dkmpc_t *c) {
    int i;
    for (i = 0; i < 4; i++) {
        c->w[i] = dk_u_hover[i];
        c->u_prev[i] = (dk_u_hover[i] - dk_u_center[i]) / dk_u_half[i];
    }
    c->has_plan = 0;
    c->plan_age = 0;
    c->z0_ok = 0;
    for (i = 0; i < 3; i++) {
        c->integral[i] = c->turned[i] = 0.0;
        c->dist[i] = 0.0;
        c->d_frame[i] = 0.0;
        c->v_next[i] = 0.0;
    }
    c->paused = 0;
    c->has_v_next = 0;
    c->finite = 1;
#if DKMPC_KO_SLOTS > 0
    c->has_path = 0;
#endif
}

void dkmpc_free(dkmpc_t *c) {
    if (c->ready) {
        free_daqp_workspace(&c->work);
        free_daqp_ldp(&c->work);
        c->ready = 0;
    }
#if DKMPC_KO_SLOTS > 0
    if (c->ko_ready) {
        free_daqp_workspace(&c->ko_work);
        free_daqp_ldp(&c->ko_work);
        c->ko_ready = 0;
    }
#endif
}

unsigned long dkmpc_sizeof(void) { return (unsigned long)sizeof(dkmpc_t); }

int dkmpc_horizon(void) { return DKMPC_H; }

long dkmpc_qp_solves(const dkmpc_t *c) { return c->solves_qp; }

/* DAQP on f = M v with the limit rows at z0; 1 with the solution in U (clipped to the bounds), else 0. */
/* f = M v into c->f and the soft limits' row bounds b0 - E [z0; d] into bu (DKMPC_M of them); 0 (and the step
 * not finite) where either is not a number */
static int linear_term_and_limits(dkmpc_t *c, const dk_real *z0, dk_real *bu) {
    int i;
    dk_real ff = 0.0;
    matvec_p(dk_M, c->vc, DKMPC_NU, DKMPC_NVC, c->f);
    for (i = 0; i < DKMPC_NU; i++) ff += c->f[i] * c->f[i];
    if (!isfinite(ff)) return c->finite = 0;
    if (DKMPC_M > 0) {
#if DKMPC_DISTURBANCE
        dk_real zd[DKMPC_N + 3]; /* the rows move with the disturbance too: [E D] [z0; d] */
        memcpy(zd, z0, sizeof(dk_real) * DKMPC_N);
        memcpy(zd + DKMPC_N, c->d_frame, sizeof(dk_real) * 3);
        matvec_p(dk_E, zd, DKMPC_M, DKMPC_N + 3, c->rowval);
#else
        matvec_p(dk_E, z0, DKMPC_M, DKMPC_N, c->rowval);
#endif
    }
    for (i = 0; i < DKMPC_M; i++) {
        bu[i] = dk_b0[i] - c->rowval[i];
        if (!isfinite(bu[i])) return c->finite = 0;
    }
    return 1;
}

/* DAQP on qp after the parts in mask changed: 1 with a finite solution x (n entries), else 0 */
static int run_daqp(dkmpc_t *c, DAQPWorkspace *work, DAQPProblem *qp, int mask, dk_real *x, dk_real *lam, int n) {
    int i;
    DAQPResult res;
    c->solves_qp++;
    if (daqp_update_ldp(mask, work, qp) < 0) return 0;
    res.x = x;
    res.lam = lam;
    daqp_solve(&res, work);
    c->qp_iterations = res.iter;
    if (res.exitflag <= 0) return 0;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* the plan x (4H scaled inputs) clipped into the input bounds, into U (x may be U); 0 where x is not finite */
static int clip_plan(const dk_real *x, dk_real *U) {
    int i;
    for (i = 0; i < DKMPC_NU; i++) {
        dk_real lo = dk_lb_sc[i % 4], hi = dk_ub_sc[i % 4], v = x[i];
        if (!isfinite(v)) return 0;
        U[i] = v > lo ? (v < hi ? v : hi) : lo;
    }
    return 1;
}

static int solve_qp(dkmpc_t *c, const dk_real *z0, dk_real *U) {
    int i;
    if (!linear_term_and_limits(c, z0, c->bu + DKMPC_NV)) return 0;
    for (i = DKMPC_NU; i < DKMPC_NV; i++) c->f[i] = dk_f_slack[i - DKMPC_NU];
    if (!run_daqp(c, &c->work, &c->qp, DAQP_UPDATE_v | DAQP_UPDATE_d, c->x_qp, c->lam, DKMPC_NV)) return 0;
    return clip_plan(c->x_qp, U);
}

/*
 * Keep-out spheres (an export with obstacle slots), as dkmpc.control.dkmpc.latent_mpc flies them: the
 * (governed) window pushed out of each ball (shaping.deflect_reference), the balls' tangent halfspaces at the
 * last plan's path shifted one step (constraints.ObstacleKeepOut.normals; a look-ahead row at the plan's end
 * extrapolated by DKMPC_KO_TAU), the unconstrained minimiser kept when it meets them, else DAQP on the QP in
 * whitened coordinates, whose keep-out rows are written each step (obstacle_qp.WhitenedQP).
 */
#if DKMPC_KO_SLOTS > 0
#define KO_NT (DKMPC_KO_K + DKMPC_KO_LOOK) /* rows of one sphere: its steps, then the look-ahead */

static void keep_out_init(dkmpc_t *c) {
    int i, r;
    memcpy(c->ko_A, dk_ko_A0, sizeof(dk_real) * DKMPC_KO_M * DKMPC_KO_NV);
    for (i = 0; i < DKMPC_KO_NV; i++) {
        c->ko_bu[i] = dk_ko_ub[i];
        c->ko_bl[i] = dk_ko_lb[i];
    }
    for (i = 0; i < DKMPC_NU; i++) { /* the input bounds, as general rows R^-1 y */
        c->ko_bu[DKMPC_KO_NV + i] = dk_ub_sc[i % 4];
        c->ko_bl[DKMPC_KO_NV + i] = dk_lb_sc[i % 4];
    }
    for (r = DKMPC_NU; r < DKMPC_KO_M; r++) {
        c->ko_bu[DKMPC_KO_NV + r] = DAQP_INF;
        c->ko_bl[DKMPC_KO_NV + r] = -DAQP_INF;
    }
    for (i = DKMPC_NU; i < DKMPC_KO_NV; i++) c->ko_f[i] = dk_ko_f_slack[i - DKMPC_NU];
    c->ko_qp.n = DKMPC_KO_NV;
    c->ko_qp.m = DKMPC_KO_NV + DKMPC_KO_M;
    c->ko_qp.ms = DKMPC_KO_NV;
    c->ko_qp.H = (dk_real *)dk_ko_hess;
    c->ko_qp.f = c->ko_f;
    c->ko_qp.A = c->ko_A;
    c->ko_qp.bupper = c->ko_bu;
    c->ko_qp.blower = c->ko_bl;
    c->ko_qp.sense = c->ko_sense;
}

/* the window's positions pushed out of each ball's radius + margin, the balls one after another */
static void deflect(dk_real *gref, int m, const dk_real *centers, const dk_real *radii) {
    int j, k, i;
    for (j = 0; j < m; j++) {
        dk_real reach = radii[j] + DKMPC_KO_MARGIN;
        for (k = 0; k <= DKMPC_H; k++) {
            dk_real *r = gref + 12 * k, d[3], n, s[3];
            const dk_real *cc = centers + 3 * ((long)k * m + j);
            for (i = 0; i < 3; i++) d[i] = r[i] - cc[i];
            n = dk_sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            if (n < reach) {
                if (n > 1e-9) {
                    for (i = 0; i < 3; i++) s[i] = d[i] / n;
                } else {
                    s[0] = s[1] = 0.0;
                    s[2] = 1.0;
                }
                for (i = 0; i < 3; i++) r[i] = cc[i] + reach * s[i];
            }
        }
    }
}

/* p (3) from the world into the heading frame of the step (cs, sn, tx, ty: the frame's turn and shift) */
static void into_frame(const dk_real *p, dk_real cs, dk_real sn, dk_real tx, dk_real ty, dk_real *out) {
    dk_real px = p[0], py = p[1];
    out[0] = cs * px + sn * py + tx;
    out[1] = -sn * px + cs * py + ty;
    out[2] = p[2];
}

/* The keep-out halfspaces at z0 (and the step's disturbance): c->ko_n, c->ko_rhs for rows k m + j; the centres
 * c->ko_c and the path (c->ko_pred, world) go into the frame by cs, sn, tx, ty; pos: the position, in it. */
static void keep_out_rows(dkmpc_t *c, int m, const dk_real *radii, const dk_real *z0, const dk_real *pos,
                          dk_real cs, dk_real sn, dk_real tx, dk_real ty) {
    dk_real zd[DKMPC_N + DKMPC_NDIST + 1], fr[3 * KO_NT], pf[3 * KO_NT], lin[3 * KO_NT], cl[3 * DKMPC_KO_SLOTS];
    int k, j, i;
    memcpy(zd, z0, sizeof(dk_real) * DKMPC_N);
    for (i = 0; i < DKMPC_NDIST; i++) zd[DKMPC_N + i] = c->d_frame[i];
    matvec_p(dk_ko_P, zd, 3 * KO_NT, DKMPC_N + DKMPC_NDIST, fr); /* the free response at the rows' steps */
    for (i = 0; i < 3 * KO_NT; i++) fr[i] += dk_ko_off[i];
    for (i = 0; i < 3 * DKMPC_KO_K; i++) pf[i] = fr[i];
    for (k = 0; k < DKMPC_KO_K; k++) {
        if (c->has_path) into_frame(c->ko_pred + 12 * dk_ko_lin[k], cs, sn, tx, ty, lin + 3 * k);
        else for (i = 0; i < 3; i++) lin[3 * k + i] = pos[i];
    }
#if DKMPC_KO_LOOK
    {
        dk_real p1[3], p0[3];
        const dk_real *cH = c->ko_c + 3 * (long)DKMPC_H * m, *cP = c->ko_c + 3 * (long)(DKMPC_H - 1) * m;
        for (i = 0; i < 3; i++) pf[3 * DKMPC_KO_K + i] = pf[3 * (DKMPC_KO_K - 1) + i] + DKMPC_KO_TAU * fr[3 * DKMPC_KO_K + i];
        for (j = 0; j < m; j++)
            for (i = 0; i < 3; i++)
                cl[3 * j + i] = cH[3 * j + i] + DKMPC_KO_TAU * (cH[3 * j + i] - cP[3 * j + i]) / DKMPC_DT;
        if (c->has_path) {
            into_frame(c->ko_pred + 12 * DKMPC_H, cs, sn, tx, ty, p1);
            into_frame(c->ko_pred + 12 * (DKMPC_H - 1), cs, sn, tx, ty, p0);
        }
        for (i = 0; i < 3; i++) {
            dk_real v = c->has_path ? (p1[i] - p0[i]) / DKMPC_DT : 0.0;
            lin[3 * DKMPC_KO_K + i] = lin[3 * (DKMPC_KO_K - 1) + i] + DKMPC_KO_TAU * v;
        }
    }
#else
    (void)cl;
#endif
    for (k = 0; k < KO_NT; k++) {
        for (j = 0; j < m; j++) {
            const dk_real *cc = k < DKMPC_KO_K ? c->ko_c + 3 * ((long)dk_ko_steps[k] * m + j) : cl + 3 * j;
            dk_real d[3], norm, *n = c->ko_n + 3 * (k * m + j);
            for (i = 0; i < 3; i++) d[i] = lin[3 * k + i] - cc[i];
            norm = dk_sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            if (norm <= 1e-9) {
                n[0] = 1.0;
                n[1] = n[2] = 0.0;
            } else {
                for (i = 0; i < 3; i++) n[i] = d[i] / norm;
            }
            c->ko_rhs[k * m + j] = n[0] * (pf[3 * k] - cc[0]) + n[1] * (pf[3 * k + 1] - cc[1]) +
                                   n[2] * (pf[3 * k + 2] - cc[2]) - (radii[j] + DKMPC_KO_MARGIN);
        }
    }
}

/* whether the plan U keeps every keep-out row (-n' p(U) <= rhs, p(U) the rows' positions along U) */
static int keeps_out(const dkmpc_t *c, int m, const dk_real *U) {
    dk_real pu[3 * KO_NT];
    int k, j;
    matvec_p(dk_ko_pos, U, 3 * KO_NT, DKMPC_NU, pu);
    for (k = 0; k < KO_NT; k++)
        for (j = 0; j < m; j++) {
            const dk_real *n = c->ko_n + 3 * (k * m + j);
            if (-(n[0] * pu[3 * k] + n[1] * pu[3 * k + 1] + n[2] * pu[3 * k + 2]) > c->ko_rhs[k * m + j]) return 0;
        }
    return 1;
}

/* DAQP on the whitened QP with this step's keep-out rows; 1 with the solution in U (clipped), else 0 */
static int solve_keep_out(dkmpc_t *c, int m, const dk_real *z0, dk_real *U) {
    int k, j, r, u;
    if (!linear_term_and_limits(c, z0, c->ko_bu + DKMPC_KO_NV + DKMPC_NU)) return 0;
    matvec_p(dk_ko_rinvt, c->f, DKMPC_NU, DKMPC_NU, c->ko_f); /* f in y: R^-T f */
    r = DKMPC_NU + DKMPC_M; /* the first keep-out row */
    for (k = 0; k < KO_NT; k++) {
        const dk_real *p0 = dk_ko_posw + (long)3 * k * DKMPC_NU, *p1 = p0 + DKMPC_NU, *p2 = p1 + DKMPC_NU;
        for (j = 0; j < m; j++, r++) {
            const dk_real *n = c->ko_n + 3 * (k * m + j);
            dk_real *a = c->ko_A + (long)r * DKMPC_KO_NV;
            if (!isfinite(c->ko_rhs[k * m + j])) return c->finite = 0;
            for (u = 0; u < DKMPC_NU; u++) a[u] = -(n[0] * p0[u] + n[1] * p1[u] + n[2] * p2[u]);
            c->ko_bu[DKMPC_KO_NV + r] = c->ko_rhs[k * m + j];
        }
    }
    for (; r < DKMPC_KO_M; r++) { /* the slots no sphere takes this step: no row */
        memset(c->ko_A + (long)r * DKMPC_KO_NV, 0, sizeof(dk_real) * DKMPC_NU);
        c->ko_bu[DKMPC_KO_NV + r] = DAQP_INF;
    }
    if (!run_daqp(c, &c->ko_work, &c->ko_qp, DAQP_UPDATE_M | DAQP_UPDATE_v | DAQP_UPDATE_d, c->ko_x, c->ko_lam,
                  DKMPC_KO_NV))
        return 0;
    matvec_p(dk_ko_rinv, c->ko_x, DKMPC_NU, DKMPC_NU, U); /* U = R^-1 y */
    return clip_plan(U, U);
}
#endif

int dkmpc_obstacle_slots(void) { return DKMPC_KO_SLOTS; }

static int step(dkmpc_t *c, const dk_real *x, const dk_real *ref, int m, const dk_real *centers,
                const dk_real *radii, dk_real *u) {
    dk_real *v = c->v, *z0 = c->zu, *U = c->zu + DKMPC_N;
    dk_real rows[2][DKMPC_DS], tx = 0.0, ty = 0.0, tyaw = 0.0, cs = 1.0, sn = 0.0;
    const dk_real *last;
    int i, k, feasible, status, have;
    if (m < 0 || m > DKMPC_KO_SLOTS) return DKMPC_ERR_OBSTACLES;
#if DKMPC_KO_SLOTS > 0
    if (m > 0 && c->has_path) dkmpc_predict(c, c->ko_pred); /* the last plan's path, before this step's data */
#else
    (void)centers;
    (void)radii;
#endif
    c->finite = 1;
    memcpy(c->s, x, sizeof(dk_real) * 12);
#if DKMPC_OBSERVER
    for (i = 0; i < 4; i++) c->s[12 + i] = c->w[i];
#endif
    integral_window(c, c->s, ref);
    observe(c, c->s);
    feedforward(c);
    governor(c, c->s, c->wref);
#if DKMPC_KO_SLOTS > 0 && DKMPC_KO_DEFLECT
    if (m > 0) deflect(c->gref, m, centers, radii);
#endif
    last = c->gref + 12 * DKMPC_H;
    memcpy(rows[0], c->s, sizeof(dk_real) * DKMPC_DS);
    memcpy(rows[1], last, sizeof(dk_real) * 12);
    for (i = 12; i < DKMPC_DS; i++) rows[1][i] = c->ff_w[i - 12];
#if DKMPC_HEADING_FRAME
    cs = dk_cos(c->s[5]);
    sn = dk_sin(c->s[5]);
    tx = -(cs * c->s[0] + sn * c->s[1]);
    ty = sn * c->s[0] - cs * c->s[1];
    tyaw = -c->s[5];
    for (k = 0; k < 2; k++) {
        dk_real *r = rows[k], px = r[0], py = r[1], vx = r[6], vy = r[7];
        r[0] = cs * px + sn * py + tx;
        r[1] = -sn * px + cs * py + ty;
        r[5] = r[5] + tyaw;
        r[6] = cs * vx + sn * vy;
        r[7] = -sn * vx + cs * vy;
    }
#endif
    c->origin[0] = c->s[0];
    c->origin[1] = c->s[1];
    c->origin[2] = c->s[5];
#if DKMPC_KO_SLOTS > 0
    for (i = 0; i < (DKMPC_H + 1) * m; i++) into_frame(centers + 3 * i, cs, sn, tx, ty, c->ko_c + 3 * i);
#endif
    encode2(c, rows[0], rows[1], v, v + DKMPC_N);
    for (k = 1; k < DKMPC_H; k++) {
        const dk_real *r = c->gref + 12 * k;
        dk_real *o = v + 2 * DKMPC_N + 12 * (k - 1);
        for (i = 0; i < 12; i++) o[i] = r[i];
#if DKMPC_HEADING_FRAME
        o[0] = cs * r[0] + sn * r[1];
        o[1] = -sn * r[0] + cs * r[1];
        o[6] = cs * r[6] + sn * r[7];
        o[7] = -sn * r[6] + cs * r[7];
#endif
    }
    i = 2 * DKMPC_N + 12 * (DKMPC_H - 1);
    memcpy(v + i, c->u_prev, sizeof(dk_real) * 4);
    v[i + 4] = 1.0;
#if DKMPC_HEADING_FRAME
    v[i + 5] = tx;
    v[i + 6] = ty;
    v[i + 7] = tyaw;
#endif
#if DKMPC_DISTURBANCE
    /* the disturbance in the model's frame: the last entries of v, and of [z0, U, d] */
    c->d_frame[0] = cs * c->dist[0] + sn * c->dist[1];
    c->d_frame[1] = cs * c->dist[1] - sn * c->dist[0];
    c->d_frame[2] = c->dist[2];
    for (i = 0; i < 3; i++) v[DKMPC_NVEC - 3 + i] = c->zu[DKMPC_N + DKMPC_NU + i] = c->d_frame[i];
#endif
    (void)tx;
    (void)ty;
    (void)tyaw;
    memcpy(z0, v, sizeof(dk_real) * DKMPC_N);
    memcpy(c->z0, v, sizeof(dk_real) * DKMPC_N);
    c->z0_ok = 1;
    for (i = 0; i < DKMPC_NVC; i++) c->vc[i] = v[dk_vcols[i]];
    matvec_p(dk_K, c->vc, DKMPC_NU, DKMPC_NVC, U);
    feasible = 1;
    for (i = 0; i < DKMPC_NU && feasible; i++) feasible = dk_fabs(U[i] - dk_u_mid[i % 4]) <= dk_u_rad[i % 4];
    if (feasible && DKMPC_NBOX > 0) matvec_from_t(dk_pboxt, c->zu, DKMPC_NBOX, NP, dk_pbox_from, c->rowval);
    for (i = 0; i < DKMPC_NBOX && feasible; i++) {
        dk_real acc = c->rowval[i] + dk_pbox_off[i];
        feasible = acc <= dk_box_hi[i] && acc >= dk_box_lo[i];
    }
#if DKMPC_KO_SLOTS > 0
    if (m > 0) {
        keep_out_rows(c, m, radii, z0, rows[0], cs, sn, tx, ty);
        for (i = 0; i < (DKMPC_KO_K + DKMPC_KO_LOOK) * m; i++)
            if (!isfinite(c->ko_rhs[i])) c->finite = 0; /* spheres that are not numbers: no solve, the fallbacks */
        if (feasible) feasible = c->finite && keeps_out(c, m, U);
    }
#endif
    c->qp_iterations = 0;
    if (feasible) {
        c->solves_unconstrained++;
        have = 1;
    } else if (!c->finite) {
        have = 0;
    } else {
#if DKMPC_KO_SLOTS > 0
        have = m > 0 ? solve_keep_out(c, m, z0, U) : solve_qp(c, z0, U);
#else
        have = solve_qp(c, z0, U);
#endif
    }
    if (have) {
        memcpy(c->plan, U, sizeof(dk_real) * DKMPC_NU);
        c->has_plan = 1;
        c->plan_age = 0;
        status = DKMPC_OK;
    } else if (c->has_plan && c->plan_age < DKMPC_H - 1) {
        memmove(c->plan, c->plan + 4, sizeof(dk_real) * (DKMPC_NU - 4));
        c->plan_age++;
        status = DKMPC_FALLBACK_PLAN;
    } else {
        c->has_plan = 0;
        status = DKMPC_FALLBACK_HOVER;
    }
    for (i = 0; i < 4; i++) {
        dk_real us;
        if (c->has_plan) {
            us = c->plan[i];
        } else {
            us = (dk_u_hover[i] - dk_u_center[i]) / dk_u_half[i];
            us = us > dk_lb_sc[i] ? (us < dk_ub_sc[i] ? us : dk_ub_sc[i]) : dk_lb_sc[i];
        }
        u[i] = us * dk_u_half[i] + dk_u_center[i];
        u[i] = u[i] > dk_u_min[i] ? (u[i] < dk_u_max[i] ? u[i] : dk_u_max[i]) : dk_u_min[i];
        c->u_prev[i] = us;
#if DKMPC_OBSERVER
        c->w[i] += DKMPC_ALPHA * (u[i] - c->w[i]);
#endif
    }
#if DKMPC_DISTURBANCE
    c->has_v_next = status == DKMPC_OK;
    if (c->has_v_next) next_velocity(c, c->zu);
#endif
#if DKMPC_INTEGRAL
    c->paused = status != DKMPC_OK;
    for (i = 0; i < 4; i++)
        if (u[i] <= dk_u_lo_tol[i] || u[i] >= dk_u_hi_tol[i]) c->paused = 1;
#endif
#if DKMPC_KO_SLOTS > 0
    c->has_path = c->finite; /* a step whose QP data were not finite leaves no path (Python keeps the one before) */
#endif
    return status;
}

int dkmpc_step(dkmpc_t *c, const dk_real *x, const dk_real *ref, dk_real *u) {
    return step(c, x, ref, 0, NULL, NULL, u);
}

int dkmpc_step_obstacles(dkmpc_t *c, const dk_real *x, const dk_real *ref, int m, const dk_real *centers,
                         const dk_real *radii, dk_real *u) {
    return step(c, x, ref, m, centers, radii, u);
}

void dkmpc_predict(const dkmpc_t *c, dk_real *pred) {
    dk_real zu[NP], cs, sn;
    int i, k;
    memcpy(zu, c->z0, sizeof(dk_real) * DKMPC_N);
    for (i = 0; i < DKMPC_NU; i++) zu[DKMPC_N + i] = c->has_plan ? c->plan[i] : 0.0;
    for (i = DKMPC_N + DKMPC_NU; i < NP; i++) zu[i] = c->d_frame[i - DKMPC_N - DKMPC_NU];
    if (!c->has_plan)
        for (i = 0; i < DKMPC_NU; i++) zu[DKMPC_N + i] = (dk_u_hover[i % 4] - dk_u_center[i % 4]) / dk_u_half[i % 4];
    matvec_from_t(dk_predt, zu, (DKMPC_H + 1) * 12, NP, dk_pred_from, pred);
    for (i = 0; i < (DKMPC_H + 1) * 12; i++) pred[i] += dk_pred_off[i];
    cs = dk_cos(c->origin[2]);
    sn = dk_sin(c->origin[2]);
    for (k = 0; k <= DKMPC_H; k++) {
        dk_real *r = pred + 12 * k, px = r[0], py = r[1], vx = r[6], vy = r[7];
#if DKMPC_HEADING_FRAME
        r[0] = cs * px - sn * py + c->origin[0];
        r[1] = sn * px + cs * py + c->origin[1];
        r[5] += c->origin[2];
        r[6] = cs * vx - sn * vy;
        r[7] = sn * vx + cs * vy;
#else
        (void)px;
        (void)py;
        (void)vx;
        (void)vy;
#endif
    }
    (void)cs;
    (void)sn;
}
