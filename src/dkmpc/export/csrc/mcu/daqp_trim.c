/*
 * The flight build's DAQP without the features the controller's QP never asks for, to keep the flash
 * small: equality elimination (the controller's rows are all inequalities: these stubs are DAQP's own
 * path with eq_reduction off, the workspace's eq left NULL), branch and bound (no binary variables),
 * hierarchies, the proximal-point solver (eps_prox = 0: the Hessian is positive definite), the AVI
 * solver and the presolve (used with branch and bound only). The MCU build compiles DAQP without
 * eq_elim.c, bnb.c, hierarchical.c, daqp_prox.c, avi.c and presolve.c and links these instead.
 * A stub that solves returns DAQP_EXIT_UNSUPPORTED (the controller then falls back, which the replay
 * reports as a status mismatch) and counts in dk_daqp_trimmed_calls (the harness reports it).
 */
#include "api.h"
#include "avi.h"
#include "bnb.h"
#include "daqp_prox.h"
#include "eq_elim.h"
#include "hierarchical.h"
#include "presolve.h"

int dk_daqp_trimmed_calls = 0;

/* equality elimination, off: nothing is ever reduced, installed or allocated */
int daqp_eq_wanted(const DAQPWorkspace *work, const DAQPProblem *qp, const int mask) {
    (void)work;
    (void)qp;
    (void)mask;
    return 0;
}
int daqp_eq_update(DAQPWorkspace *work, DAQPProblem *qp, int mask, int (*update_ldp)(int, DAQPWorkspace *, DAQPProblem *)) {
    (void)work;
    (void)qp;
    (void)mask;
    (void)update_ldp;
    dk_daqp_trimmed_calls++;
    return DAQP_EXIT_UNSUPPORTED;
}
void daqp_eq_deactivate(DAQPWorkspace *work) { (void)work; }
int daqp_eq_install(DAQPWorkspace *work) {
    (void)work;
    return 0;
}
void daqp_eq_restore(DAQPWorkspace *work) { (void)work; }
void daqp_eq_expand(DAQPResult *res, DAQPWorkspace *work) {
    (void)res;
    (void)work;
    dk_daqp_trimmed_calls++;
}
void free_daqp_eq(DAQPWorkspace *work) { (void)work; }

/* the solvers the controller's QP never reaches */
int daqp_bnb(DAQPWorkspace *work) {
    (void)work;
    dk_daqp_trimmed_calls++;
    return DAQP_EXIT_UNSUPPORTED;
}
int daqp_hiqp(DAQPWorkspace *work, c_float *lambda) {
    (void)work;
    (void)lambda;
    dk_daqp_trimmed_calls++;
    return DAQP_EXIT_UNSUPPORTED;
}
int daqp_prox(DAQPWorkspace *work) {
    (void)work;
    dk_daqp_trimmed_calls++;
    return DAQP_EXIT_UNSUPPORTED;
}
int daqp_bnb_prox(DAQPWorkspace *work) {
    (void)work;
    dk_daqp_trimmed_calls++;
    return DAQP_EXIT_UNSUPPORTED;
}
int daqp_solve_avi(DAQPWorkspace *work) {
    (void)work;
    dk_daqp_trimmed_calls++;
    return DAQP_EXIT_UNSUPPORTED;
}
DAQPProblem *daqp_presolve(DAQPWorkspace *work, DAQPProblem *qp) {
    (void)work;
    dk_daqp_trimmed_calls++;
    return qp;
}
