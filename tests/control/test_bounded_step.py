"""Bounding a constrained step: the whitened QP of obstacle steps, limits on a subset of steps, the iteration cap."""

from __future__ import annotations

import numpy as np
import pytest

from dkmpc.control.base import ObstacleWindow, Status
from dkmpc.control.dkmpc.constraints import spread_steps
from dkmpc.control.dkmpc.latent_config import LatentMPCConfig
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.obstacle_qp import WhitenedQP
from dkmpc.control.dkmpc.qp import INF, FixedHessianQP, solve_qp_reference
from dkmpc.errors import ConfigError, SolverError
from dkmpc.plant.profiles import PELICAN

BOUNDS = dict(u_min_rad_s=PELICAN.rotor_speed_min_rad_s, u_max_rad_s=PELICAN.rotor_speed_max_rad_s)


def _problem(rng, nu, ns, m):
    a = rng.normal(size=(nu, nu))
    h = np.zeros((nu + ns, nu + ns))
    h[:nu, :nu] = a @ a.T + nu * np.eye(nu)
    h[nu:, nu:] = np.diag(rng.uniform(1.0, 3.0, ns))
    lb = np.r_[np.full(nu, -0.3), np.zeros(ns)]
    ub = np.r_[np.full(nu, 0.3), np.full(ns, INF)]
    G = np.hstack([rng.normal(size=(m, nu)), -np.eye(ns)[rng.integers(0, ns, m)]])
    return h, lb, ub, G


def test_whitened_qp_equals_the_plain_qp_and_the_reference():
    rng = np.random.default_rng(0)
    h, lb, ub, G = _problem(rng, 3, 1, 3)
    plain = FixedHessianQP(h, lb, ub, G)
    white = WhitenedQP(h, lb, ub, G, 3, max_iter=1000)
    for _ in range(20):
        f, ubA = rng.normal(size=4) * 3, rng.normal(size=3) - 0.5
        a = plain.solve(f, lbA=np.full(3, -INF), ubA=ubA)
        b = white.solve(f, lbA=np.full(3, -INF), ubA=ubA)
        ref = solve_qp_reference(h, f, lb, np.where(ub >= INF, np.inf, ub), G, None, ubA)
        assert a.ok and b.ok
        np.testing.assert_allclose(b.x, ref, atol=1e-8)
        np.testing.assert_allclose(a.x, b.x, atol=1e-8)
    # new rows, given in whitened coordinates, give the plain QP's answer with those rows
    G2 = G + 0.1 * rng.normal(size=G.shape)
    f, ubA = rng.normal(size=4), np.full(3, -0.2)
    a = plain.solve(f, lbA=np.full(3, -INF), ubA=ubA, G=G2)
    b = white.solve(f, lbA=np.full(3, -INF), ubA=ubA, G_white=white.white_rows(G2))
    np.testing.assert_allclose(a.x, b.x, atol=1e-8)
    with pytest.raises(SolverError, match="diagonal"):
        h_bad = h.copy()
        h_bad[0, 3] = h_bad[3, 0] = 0.1
        WhitenedQP(h_bad, lb, ub, G, 3, max_iter=10)


@pytest.mark.parametrize("H, count", [(5, 8), (10, 8), (25, 8), (25, 6), (60, 8), (3, 2)])
def test_spread_steps_are_distinct_and_span_the_horizon(H, count):
    steps = spread_steps(H, count)
    assert steps[0] == 1 and steps[-1] == H
    assert len(steps) == min(H, count) and np.all(np.diff(steps) >= 1)
    assert np.array_equal(spread_steps(H, None), np.arange(1, H + 1))
    with pytest.raises(ConfigError):
        spread_steps(H, 1)


def test_limits_on_a_subset_of_steps_hold_there(km):
    m = km.hover()
    H = 20
    x, ref = np.zeros(12), np.zeros((H + 1, 12))
    ref[:, 0] = 3.0  # far away: the tilt limit binds
    cfg = dict(horizon=H, governor_distance_m=None, state_abs_max={"pitch": 0.05, "roll": 0.05}, **BOUNDS)
    every = LatentMPC(m, LatentMPCConfig(**cfg))
    some = LatentMPC(m, LatentMPCConfig(limit_steps=6, **cfg))
    assert some.box is not None and every.box is not None
    assert list(some.box.steps) == list(spread_steps(H, 6)) and some.box.G.shape[0] == 2 * 6 * 2
    a, b = every.compute(x, ref), some.compute(x, ref)
    assert a.predicted_x is not None and b.predicted_x is not None
    tilt = np.abs(b.predicted_x[some.box.steps, 3:5])
    assert np.all(tilt <= 0.05 + 1e-6)  # the slack stays zero: the limits hold at their steps
    assert np.all(np.abs(a.predicted_x[1:, 3:5]) <= 0.05 + 1e-6)


def test_an_iteration_cap_flies_the_shifted_plan_then_hover(km):
    m = km.hover()
    H = 10
    x, ref = np.zeros(12), np.zeros((H + 1, 12))
    cfg = dict(horizon=H, governor_distance_m=None, state_abs_max={"pitch": 0.02, "roll": 0.02}, **BOUNDS)
    ctrl = LatentMPC(m, LatentMPCConfig(**cfg))
    assert ctrl.compute(x, ref).status == Status.OK  # at hover nothing binds: a plan
    capped = LatentMPC(m, LatentMPCConfig(qp_iter_limit=1, **cfg))
    assert capped.compute(x, ref).status == Status.OK
    ref[:, 0] = 3.0  # the limits bind: one iteration is not enough
    statuses = [capped.compute(x, ref).status for _ in range(H)]
    assert statuses[0] == Status.FALLBACK_PLAN and statuses[-1] == Status.FALLBACK_HOVER
    assert ctrl.compute(x, ref).status == Status.OK  # uncapped, the same step solves
    with pytest.raises(ConfigError, match="qp_iter_limit"):
        LatentMPCConfig(qp_iter_limit=0)
    with pytest.raises(ConfigError, match="limit_steps"):
        LatentMPCConfig(limit_steps=1)


def test_max_obstacles_sets_the_obstacle_qps_up_before_the_first_step(km):
    m = km.hover()
    H = 10
    cfg = dict(horizon=H, governor_distance_m=None, state_abs_max={"pitch": 0.3, "roll": 0.3}, **BOUNDS)
    ready = LatentMPC(m, LatentMPCConfig(max_obstacles=2, **cfg))
    lazy = LatentMPC(m, LatentMPCConfig(**cfg))
    rows = [ready.keep_out.row_count(k) for k in range(3)]
    assert sorted(ready._layouts) == rows and sorted(lazy._layouts) == [0]  # the obstacle-free QP always
    x, ref = np.zeros(12), np.zeros((H + 1, 12))
    ref[:, 0] = 1.0
    centers = np.tile([[0.5, 0.05, 0.0], [0.8, -0.3, 0.1]], (H + 1, 1, 1))  # two spheres on the way
    window = ObstacleWindow(centers, np.array([0.2, 0.2]))
    for _ in range(3):
        a, b = ready.compute(x, ref, window), lazy.compute(x, ref, window)
        np.testing.assert_allclose(a.u, b.u, rtol=1e-12)
    assert sorted(ready._layouts) == rows  # nothing set up in the steps
    assert ready.solve_counts["qp"] > 0  # the keep-out rows bound
    with pytest.raises(ConfigError, match="max_obstacles"):
        LatentMPCConfig(max_obstacles=-1)
