/*
 * DK-MPC as a self-contained C99 controller, written by `dkmpc export`.
 *
 * One step takes the 12-state measurement [px py pz (m, world, z up), roll pitch yaw (rad, ZYX),
 * vx vy vz (m/s, world), p q r (rad/s, body)] and the reference window ((H+1) x 12, row-major,
 * row 0 = now) and gives the four rotor-speed commands [rad/s]. It runs the rotor observer of a
 * rotor-state model, the reference governor, the heading frame, the encoder, the condensed QP
 * (the unconstrained minimiser when it meets every limit, else DAQP), the keep-out rows of obstacles
 * (an export of a preset with obstacle slots, DKMPC_KO_SLOTS > 0: dkmpc_step_obstacles) and the fallbacks
 * (the shifted previous plan, then hover), as the Python pilot does.
 *
 * Memory: everything lives in a dkmpc_t the caller owns (static or on the stack, about
 * sizeof(dkmpc_t) bytes); dkmpc_init asks DAQP for its workspace once (malloc), dkmpc_step
 * allocates nothing. Needs a C99 compiler and libm.
 *
 * Precision: dk_real (dkmpc_params.h) is double, or float where the build defines DAQP_SINGLE_PRECISION
 * (DAQP's c_float; the numbers, the state, the reference and the commands are then all float).
 */
#ifndef DKMPC_CONTROLLER_H
#define DKMPC_CONTROLLER_H

#include "dkmpc_params.h"
#include "types.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Status of a step (the Python controller's Status). */
#define DKMPC_OK 0
#define DKMPC_FALLBACK_PLAN 1
#define DKMPC_FALLBACK_HOVER 2
/* dkmpc_step_obstacles given more spheres than the export's slots (DKMPC_KO_SLOTS): no command */
#define DKMPC_ERR_OBSTACLES (-1)

typedef struct {
    dk_real w[4];                 /* rotor observer: estimated rotor speeds [rad/s] */
    dk_real u_prev[4];            /* the command sent last, scaled */
    dk_real plan[DKMPC_NU];       /* the plan, scaled inputs, step-major */
    int has_plan;
    int plan_age;
    dk_real integral[3];          /* integral action: the integrated position error [m s], world frame */
    dk_real turned[3];            /* the same integral turned with the path (DKMPC_I_PATH of the shift) */
    int paused;                   /* the last command saturated or the step fell back: the integral holds */
    dk_real dist[3];              /* disturbance observer: the acceleration estimate [m/s^2], world frame */
    dk_real v_next[3];            /* the velocity the last plan predicted for this step [m/s], world frame */
    int has_v_next;
    dk_real d_frame[3];           /* this step's disturbance in the model's frame */
    dk_real ff_w[4];              /* the rotor feed-forward of the window's last row [rad/s] */
    /* scratch */
    dk_real s[DKMPC_DS];
    dk_real wref[(DKMPC_H + 1) * 12]; /* the window after the integral shift and the feed-forward's tilt cap */
    dk_real gref[(DKMPC_H + 1) * 12];
    dk_real v[DKMPC_NVEC];
    dk_real vc[DKMPC_NVC];        /* the entries of v that K and M read (dk_vcols) */
    dk_real zu[DKMPC_N + DKMPC_NU + DKMPC_NDIST]; /* [z0, U, d] */
    dk_real f[DKMPC_NV];
    dk_real bu[DKMPC_NV + DKMPC_M];
    dk_real bl[DKMPC_NV + DKMPC_M];
    dk_real x_qp[DKMPC_NV];
    dk_real lam[DKMPC_NV + DKMPC_M];
    int sense[DKMPC_NV + DKMPC_M];
    dk_real rowval[DKMPC_M + DKMPC_NBOX + 1]; /* E z0 or the box rows' predictions */
    dk_real h0[2][DKMPC_WMAX];
    dk_real h1[2][DKMPC_WMAX];
    dk_real z0[DKMPC_N];          /* the last step's latent */
    dk_real origin[3];            /* its frame: x0, y0, yaw0 */
    int z0_ok;
    int qp_iterations;           /* DAQP iterations of the last solve (0: no solve) */
    long solves_unconstrained;
    long solves_qp;
    /* DAQP */
    DAQPProblem qp;
    DAQPWorkspace work;
    int ready;
#if DKMPC_KO_SLOTS > 0
    /* keep-out spheres (dkmpc.control.dkmpc.constraints.ObstacleKeepOut): the QP in whitened coordinates
     * y = R U (dkmpc.control.dkmpc.obstacle_qp.WhitenedQP), its rows [R^-1; box rows; keep-out rows] */
    int has_path;                 /* the last step left a prediction: the keep-out is linearised about it */
    dk_real ko_pred[(DKMPC_H + 1) * 12];             /* that prediction (world frame) */
    dk_real ko_c[(DKMPC_H + 1) * DKMPC_KO_SLOTS * 3]; /* this step's centres, in the model's frame */
    dk_real ko_n[DKMPC_KO_ROWS * 3];                 /* the rows' unit normals, row k m + j */
    dk_real ko_rhs[DKMPC_KO_ROWS];                   /* and right-hand sides */
    dk_real ko_A[DKMPC_KO_M * DKMPC_KO_NV];
    dk_real ko_f[DKMPC_KO_NV];
    dk_real ko_bu[DKMPC_KO_NV + DKMPC_KO_M];
    dk_real ko_bl[DKMPC_KO_NV + DKMPC_KO_M];
    dk_real ko_x[DKMPC_KO_NV];
    dk_real ko_lam[DKMPC_KO_NV + DKMPC_KO_M];
    int ko_sense[DKMPC_KO_NV + DKMPC_KO_M];
    DAQPProblem ko_qp;
    DAQPWorkspace ko_work;
    int ko_ready;
#endif
    int finite;                   /* the last step's QP data were finite (else it left no prediction) */
} dkmpc_t;

/* Set up (DAQP's workspace is allocated here, once). Returns 0, or DAQP's negative exit flag. */
int dkmpc_init(dkmpc_t *c);
/* Forget the plan and the previous command; the observer back at hover. */
void dkmpc_reset(dkmpc_t *c);
/* One step: x (12), ref ((H+1) x 12, row-major) -> u (4) [rad/s], inside the bounds. Returns a status. */
int dkmpc_step(dkmpc_t *c, const dk_real *x, const dk_real *ref, dk_real *u);
/* One step among m keep-out spheres: centres ((H+1) x m x 3, row-major, world frame, row 0 = now) [m] and
 * radii (m, the vehicle's own included) [m]. m = 0 is dkmpc_step; m > DKMPC_KO_SLOTS returns DKMPC_ERR_OBSTACLES. */
int dkmpc_step_obstacles(dkmpc_t *c, const dk_real *x, const dk_real *ref, int m, const dk_real *centers,
                         const dk_real *radii, dk_real *u);
/* The spheres an obstacle step takes at most (DKMPC_KO_SLOTS; 0: an export without keep-out rows). */
int dkmpc_obstacle_slots(void);
/* The predicted states ((H+1) x 12, world frame) along the current plan from the last step's state. */
void dkmpc_predict(const dkmpc_t *c, dk_real *pred);
/* Give DAQP's workspace back. */
void dkmpc_free(dkmpc_t *c);
/* sizeof(dkmpc_t), for bindings that allocate it themselves. */
unsigned long dkmpc_sizeof(void);
/* The horizon H the controller was exported for. */
int dkmpc_horizon(void);
/* How many steps since dkmpc_init ran DAQP (the others took the unconstrained shortcut or fell back). */
long dkmpc_qp_solves(const dkmpc_t *c);

#ifdef __cplusplus
}
#endif
#endif
