import numpy as np
import pytest

from dkmpc.control.base import Status
from dkmpc.errors import ConfigError
from dkmpc.sim.closed_loop import Arena, ExitStatus, run_closed_loop
from dkmpc.sim.metrics import metrics_dict
from dkmpc.sim.obstacles import Obstacle, ObstacleSet
from dkmpc.sim.references import circle, step_sequence


def _hold(pos=(0.0, 0.0, 1.0), seconds=2.0):
    return step_sequence([[*pos, 0.0]], hold_s=seconds)


def test_records_shapes_and_windows(fakes):
    ref = circle(duration_s=3.0)
    ctrl = fakes.FakePD(horizon=7)
    res = run_closed_loop(fakes.FakePlant(), ctrl, ref, ref.states(1)[0], duration_s=2.0)
    assert res.x.shape == (201, 12) and res.u.shape == (200, 4) and res.ref.shape == (201, 12)
    assert len(res.status) == 200 and res.solve_time_s.shape == (200,)
    np.testing.assert_allclose(res.t_s[-1], 2.0)
    assert res.horizon == 7 and res.controller == "FakePD" and not res.crashed
    assert all(w.shape == (8, 12) for w in ctrl.windows)
    np.testing.assert_array_equal(ctrl.windows[50], ref.window(50, 7))
    np.testing.assert_array_equal(res.ref, ref.states(201))
    no_h = fakes.FakePD()
    run_closed_loop(fakes.FakePlant(), no_h, ref, ref.states(1)[0], duration_s=0.1)
    assert all(w.shape == (2, 12) for w in no_h.windows)


def test_pd_tracks_circle_on_fake_plant(fakes):
    ref = circle(radius_m=1.0, speed_m_s=1.0, duration_s=8.0)
    res = run_closed_loop(fakes.FakePlant(), fakes.FakePD(), ref, ref.states(1)[0], duration_s=8.0)
    m = metrics_dict(res)
    assert m["r2_position"] > 0.999
    assert m["rmse_position_m"] < 0.01


def test_crash_below_floor_stops_cleanly(fakes):
    class Falling(fakes.FakePD):
        def compute(self, x, ref, obstacles=None):
            res = super().compute(x, ref, obstacles)
            res.u = np.full(4, 100.0)  # minimum thrust
            return res

    res = run_closed_loop(
        fakes.FakePlant(), Falling(), _hold(seconds=5.0), fakes.hover_state((0, 0, 0.5)), duration_s=5.0
    )
    assert res.crashed and res.exit is ExitStatus.BELOW_FLOOR and "below floor" in res.crash_reason
    # z = 0.5 - 0.5 * 4 t^2 with a = K_T * 4 * 400 = 16 m/s^2 ... below 0 after ~0.25 s
    assert 0.2 < res.t_s[-1] < 0.3
    assert res.x.shape[0] == res.u.shape[0] + 1 == res.ref.shape[0]
    m = metrics_dict(res)
    assert m["crashed"] and m["completed_fraction"] < 0.1
    assert m["saturated_fraction"] == 1.0


def test_arena_exit_and_tilt():
    a = Arena(lo_m=(-1, -1, 0), hi_m=(1, 1, 3))
    x = np.zeros(12)
    x[2] = 1.0
    assert a.check(x) is None
    x[0] = 1.5
    assert a.check(x)[0] is ExitStatus.LEFT_ARENA and "left the arena" in a.check(x)[1]
    x[0], x[3] = 0.0, np.deg2rad(85)
    assert a.check(x)[0] is ExitStatus.TILT and "tilt 85 deg" in a.check(x)[1]
    x[3] = np.nan
    assert a.check(x) == (ExitStatus.NONFINITE, "non-finite state")
    with pytest.raises(ConfigError):
        Arena(lo_m=(0, 0, 0), hi_m=(1, -1, 1))


def test_bad_commands_are_guarded_and_reported(fakes):
    res = run_closed_loop(
        fakes.FakePlant(), fakes.BadController(nan_at=3, oob_at=5), _hold(), fakes.hover_state(), duration_s=0.1
    )
    assert res.status[3] == Status.BUG_NONFINITE and res.status[5] == Status.BUG_OUT_OF_BOUNDS
    np.testing.assert_array_equal(res.u[3], res.u[2])
    np.testing.assert_array_equal(res.u[5], np.full(4, 900.0))
    assert len(res.bugs) == 2 and np.all(np.isfinite(res.x))
    m = metrics_dict(res)
    assert m["controller_bugs"] == 2 and m["solver_failures"] == 2


def test_obstacles_passed_and_clearance(fakes):
    # a sphere of radius 0.3 flies through the hovering vehicle at t = 1 s
    obs = ObstacleSet(
        [Obstacle.crossing((0, 0, 1), 1.0, (1.0, 0, 0), 0.3), Obstacle.linear((5, 5, 1), (0, 0, 0), 0.5)], 0.01
    )
    ctrl = fakes.FakePD(horizon=4)
    res = run_closed_loop(
        fakes.FakePlant(), ctrl, _hold(), fakes.hover_state(), duration_s=2.0, obstacles=obs, vehicle_radius_m=0.1
    )
    window = ctrl.obstacle_calls[30]
    assert window.centers_m.shape == (5, 2, 3)
    np.testing.assert_allclose(window.centers_m, obs.centers(30, 4))
    np.testing.assert_allclose(window.radii_m, [0.4, 0.6])
    assert res.clearance_m.shape == (201, 2)
    m = metrics_dict(res)
    assert m["collisions"] == 1
    assert m["min_clearance_m"] == pytest.approx(-0.4, abs=1e-9)
    np.testing.assert_allclose(res.clearance_m[0], [1.0 - 0.4, np.hypot(5, 5) - 0.6])


def test_dt_mismatch_and_bad_x0(fakes):
    with pytest.raises(ConfigError, match="dt_s"):
        run_closed_loop(fakes.FakePlant(dt_s=0.02), fakes.FakePD(), _hold(), fakes.hover_state(), duration_s=1)
    with pytest.raises(ConfigError, match="x0"):
        run_closed_loop(fakes.FakePlant(), fakes.FakePD(), _hold(), np.zeros(3), duration_s=1)


def test_estimator_feeds_the_controller_and_records_the_commands(fakes):
    """The estimator slot: the controller sees the estimator's state, the estimator the applied commands."""

    class Offset:
        state_dim = 12

        def __init__(self):
            self.commands, self.resets = [], 0

        def reset(self):
            self.resets += 1

        def estimate(self, m):
            return m.x + np.r_[0.5, np.zeros(11)]  # believes it is 0.5 m further in x

        def update(self, u):
            self.commands.append(np.array(u))

    est, ctrl = Offset(), fakes.FakePD(horizon=2)
    res = run_closed_loop(
        fakes.FakePlant(), ctrl, _hold(seconds=4.0), fakes.hover_state(), duration_s=4.0, estimator=est
    )
    assert est.resets == 1 and len(est.commands) == res.n_steps
    np.testing.assert_array_equal(np.array(est.commands), res.u)
    np.testing.assert_allclose(res.x[-1, 0], -0.5, atol=0.02)  # it flies where its estimate says x = 0
    plain = run_closed_loop(
        fakes.FakePlant(), fakes.FakePD(horizon=2), _hold(seconds=4.0), fakes.hover_state(), duration_s=4.0
    )
    np.testing.assert_allclose(plain.x[-1, 0], 0.0, atol=0.02)


def test_fleet_of_one_equals_the_single_run_and_records_rotor_speeds(fakes):
    from dkmpc.sim.closed_loop import run_fleet
    from dkmpc.sim.fleet import PilotFleet, PlantList

    ref = circle(duration_s=2.0)
    one = run_closed_loop(fakes.FakePlant(), fakes.FakePD(horizon=3), ref, ref.states(1)[0], duration_s=1.5)
    two = run_fleet(
        PlantList([fakes.FakePlant(), fakes.FakePlant()]),
        PilotFleet([fakes.FakePD(horizon=3), fakes.FakePD(horizon=3)]),
        [ref, ref],
        np.stack([ref.states(1)[0], ref.states(1)[0] + np.r_[0.0, 0.0, 0.1, np.zeros(9)]]),
        duration_s=1.5,
    )
    np.testing.assert_array_equal(two[0].x, one.x)
    np.testing.assert_array_equal(two[0].u, one.u)
    assert not np.allclose(two[1].x, one.x)
    np.testing.assert_array_equal(one.rotor_speeds[1:], one.u)  # the fake plant's rotors follow at once
    assert one.rotor_speeds.shape == (one.n_steps + 1, 4) and one.exit is ExitStatus.COMPLETED


def test_the_collector_is_held_off_inside_the_loop_and_restored_after():
    import gc

    from dkmpc.sim.closed_loop import collector_held

    assert gc.isenabled()
    with collector_held():
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with collector_held():
            pass
        assert not gc.isenabled()  # a caller that had it off keeps it off
    finally:
        gc.enable()
    with pytest.raises(RuntimeError), collector_held():
        raise RuntimeError("a failing step")
    assert gc.isenabled()


class _FailingEvery:
    """Wraps FakePD; reports a failed solve (a fallback flown) on every ``every``-th step."""

    def __init__(self, fakes, every: int) -> None:
        self.inner, self.every, self.k = fakes.FakePD(), every, 0
        self.dt_s, self.horizon, self.state_dim = self.inner.dt_s, None, 12

    def reset(self) -> None:
        self.k = 0

    def compute(self, x, ref, obstacles=None):
        res = self.inner.compute(x, ref, obstacles)
        self.k += 1
        if self.k % self.every == 0:
            res.status = Status.FALLBACK_HOVER
        return res


@pytest.mark.parametrize("every, failed", [(1, True), (10, True), (25, False)])
def test_a_run_whose_solver_fails_past_the_share_is_failed_and_said(fakes, every, failed):
    from dkmpc.experiments.common import solver_warnings
    from dkmpc.sim.metrics import MAX_SOLVER_FAILURE_SHARE, metrics_dict

    ref = _hold()
    res = run_closed_loop(fakes.FakePlant(), _FailingEvery(fakes, every), ref, ref.states(1)[0], duration_s=1.0)
    m = metrics_dict(res)
    assert m["solver_failures"] == 100 // every and m["solver_failure_share"] == pytest.approx(1 / every)
    assert m["solver_failed"] is (1 / every > MAX_SOLVER_FAILURE_SHARE) is failed
    lines = solver_warnings({"paths": {"hold": {"x": m}}})
    assert len(lines) == int(failed) and (not failed or f"{100 // every} steps" in lines[0])


def test_a_controller_at_another_rate_than_the_loop_is_refused(fakes):
    ref = _hold()
    with pytest.raises(ConfigError, match="controller runs at 5 Hz"):
        run_closed_loop(fakes.FakePlant(), fakes.FakePD(dt_s=0.2), ref, ref.states(1)[0], duration_s=0.5)
