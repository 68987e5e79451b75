"""The compiled backend (dkmpc.export.backend): a pilot flown through its C step equals its Python reference."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from dkmpc.control.base import Measurement, ObstacleWindow, Status
from dkmpc.control.presets import pilot_motor_tau_s, preset_pilot
from dkmpc.errors import ConfigError
from dkmpc.experiments.factories import DkmpcFactory
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.export.backend import backend_mode, compiled_pilot
from dkmpc.export.c_controller import CController
from dkmpc.export.daqp_source import ExportError, daqp_sources
from dkmpc.export.replay import record_flight
from dkmpc.export.verify import StepObstacles, compiler, replay_python, stack_flights, stack_obstacles
from dkmpc.koopman.io import load_numpy_model
from dkmpc.plant.profiles import PELICAN

H = 6


@pytest.fixture(scope="module")
def model():
    return load_numpy_model(shipped_model_path())


@pytest.fixture(scope="module")
def can_build():
    if compiler() is None or shutil.which("make") is None:
        pytest.skip("no C compiler or make on this machine")
    try:
        daqp_sources()
    except ExportError as exc:
        pytest.skip(f"DAQP's C sources are not available: {exc}")


def _python(model, **overrides):
    return preset_pilot(model, H, "default", PELICAN, overrides or None, PELICAN.motor_tau_s)


def test_the_c_pilot_flies_the_python_pilots_commands(model, can_build):
    flown, backend = compiled_pilot(_python(model), PELICAN.motor_tau_s, "c")
    assert backend.name == "c" and isinstance(flown.controller, CController) and backend.library
    _, second = compiled_pilot(_python(model), PELICAN.motor_tau_s, "c")
    assert second.reason.startswith("loaded") and second.library == backend.library  # built once, then reused
    rec = _python(model)
    flights = [record_flight("raw_steps", rec, PELICAN, max_steps=300), record_flight("wind_circle", rec, PELICAN)]
    xs, refs = stack_flights(flights, H)
    c, py = replay_python(flown, xs, refs), replay_python(_python(model), xs, refs)
    assert c["status"] == py["status"]
    np.testing.assert_allclose(c["u"], py["u"], rtol=0, atol=1e-6)
    other = replay_python(_python(model, r_input=1.0), xs, refs)  # negative control: another pilot differs
    assert np.abs(other["u"] - c["u"]).max() > 1e-1
    assert flown.tilt_limit_rad == rec.tilt_limit_rad and flown.training_range == rec.training_range


def test_a_c_steps_prediction_is_the_pythons_until_the_next_step(model, can_build):
    flown, _ = compiled_pilot(_python(model), PELICAN.motor_tau_s, "c")
    ref = _python(model)
    xs, refs = stack_flights([record_flight("fast_circle", ref, PELICAN, max_steps=60)], H)
    for pilot in (flown, ref):
        pilot.controller.reset()
        pilot.estimator.reset()
    for k in range(xs.shape[0]):
        a = flown.controller.compute(flown.estimator.estimate(Measurement(xs[k])), refs[k])
        flown.estimator.update(a.u)
        b = ref.controller.compute(ref.estimator.estimate(Measurement(xs[k])), refs[k])
        ref.estimator.update(b.u)
        np.testing.assert_allclose(a.predicted_x, b.predicted_x, rtol=0, atol=1e-8)
    stale = flown.controller.compute(xs[0], refs[0])
    flown.controller.compute(xs[1], refs[1])
    with pytest.raises(ConfigError, match="next step"):
        _ = stale.predicted_x


def _avoid(model, **overrides):
    return preset_pilot(model, H, "obstacles", PELICAN, overrides or None, motor_tau_s=PELICAN.motor_tau_s)


def test_the_c_pilot_flies_the_python_pilots_keep_out(model, can_build):
    flown, backend = compiled_pilot(_avoid(model), PELICAN.motor_tau_s, "c", obstacles=True)
    assert backend.name == "c" and flown.controller.obstacle_slots == 3
    rec = _avoid(model)
    flights = [
        record_flight("avoid_crossing", rec, PELICAN, max_steps=400),
        record_flight("avoid_head_on", rec, PELICAN),
    ]
    xs, refs = stack_flights(flights, H)
    obstacles = stack_obstacles(flights, H)
    c, py = replay_python(flown, xs, refs, obstacles), replay_python(_avoid(model), xs, refs, obstacles)
    assert c["status"] == py["status"]
    np.testing.assert_allclose(c["u"], py["u"], rtol=0, atol=1e-6)
    blind = replay_python(_avoid(model), xs, refs)  # negative controls: no spheres, a wider margin
    wide = replay_python(_avoid(model, obstacle_margin_m=0.8), xs, refs, obstacles)
    assert np.abs(blind["u"] - c["u"]).max() > 1.0 and np.abs(wide["u"] - c["u"]).max() > 1.0
    py_pilot = _avoid(model)
    replay_python(py_pilot, xs, refs, obstacles)  # both pilots now as the replay left them
    replay_python(flown, xs, refs, obstacles)
    lost = ObstacleWindow(np.full((H + 1, 1, 3), np.nan), np.ones(1))  # a sphere that is not a number
    a = flown.controller.compute(xs[-1], refs[-1], lost)
    b = py_pilot.controller.compute(
        np.concatenate([xs[-1], py_pilot.estimator.estimate(Measurement(xs[-1]))[12:]]), refs[-1], lost
    )
    assert a.status == b.status != Status.OK
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-6)
    too_many = ObstacleWindow(np.zeros((H + 1, 4, 3)), np.ones(4))
    with pytest.raises(ConfigError, match="at most 3 obstacles"):
        flown.controller.compute(xs[0], refs[0], too_many)


def test_the_c_keep_out_follows_the_python_one_as_the_spheres_come_and_go(model, can_build):
    """Steps with 0, 1, 2 and 3 spheres in turn: the C step's empty slots and the Python step's layout per count
    give the same commands."""
    flown, _ = compiled_pilot(_avoid(model), PELICAN.motor_tau_s, "c", obstacles=True)
    rec = _avoid(model)
    fl = record_flight("avoid_crossing", rec, PELICAN, max_steps=500)
    xs, refs = stack_flights([fl], H)
    base = stack_obstacles([fl], H)
    assert base is not None
    rng = np.random.default_rng(3)
    T, slots = xs.shape[0], 3
    counts = np.repeat(rng.integers(0, slots + 1, T // 20 + 1), 20)[:T].astype(np.intc)
    centers = np.zeros((T, H + 1, slots, 3))
    radii = np.zeros((T, slots))
    m0 = base.radii_m.shape[1]
    for j in range(slots):  # the flight's own spheres, then copies of them moved aside
        centers[:, :, j] = base.centers_m[:, :, j % m0] + np.array([0.0, 0.6 * (j // m0), 0.3 * (j // m0)])
        radii[:, j] = base.radii_m[:, j % m0]
    mixed = StepObstacles(counts, centers, radii)
    c, py = replay_python(flown, xs, refs, mixed), replay_python(_avoid(model), xs, refs, mixed)
    assert set(counts.tolist()) == {0, 1, 2, 3} and c["status"] == py["status"]
    np.testing.assert_allclose(c["u"], py["u"], rtol=0, atol=1e-6)
    same = replay_python(_avoid(model), xs, refs, base)  # negative control: the flight's own spheres only
    assert np.abs(same["u"] - c["u"]).max() > 1.0


def test_obstacles_for_a_pilot_without_slots_stay_in_python(model, can_build):
    # no QP set up for spheres (max_obstacles 0), but given them in flight: Python, which builds QPs for any count
    bare = _avoid(model, max_obstacles=0)
    same, backend = compiled_pilot(bare, PELICAN.motor_tau_s, "auto", obstacles=True)
    assert same is bare and backend.name == "python" and "no obstacle slots" in backend.reason
    with pytest.raises(ExportError, match="the C backend cannot fly this pilot: the pilot will be given obstacles"):
        compiled_pilot(bare, PELICAN.motor_tau_s, "c", obstacles=True)
    flown, backend = compiled_pilot(bare, PELICAN.motor_tau_s, "auto")  # without spheres it flies in C
    assert backend.name == "c" and flown.controller.obstacle_slots == 0


def test_the_backend_is_chosen_by_name_or_environment(model, monkeypatch):
    pilot = _python(model)
    same, backend = compiled_pilot(pilot, PELICAN.motor_tau_s, "python")
    assert same is pilot and backend.name == "python"
    monkeypatch.setenv("DKMPC_BACKEND", "Python")
    assert backend_mode() == "python" and compiled_pilot(pilot, PELICAN.motor_tau_s)[0] is pilot
    monkeypatch.setenv("DKMPC_BACKEND", "gpu")
    with pytest.raises(ConfigError, match="DKMPC_BACKEND='gpu'; expected one of auto, c, python"):
        backend_mode()
    monkeypatch.delenv("DKMPC_BACKEND")
    assert backend_mode() == "auto"


def test_without_a_compiler_auto_flies_python_and_c_says_why(model, monkeypatch):
    from dkmpc.export import backend as b

    monkeypatch.setattr(b, "compiler", lambda: None)
    pilot = _python(model)
    same, backend = compiled_pilot(pilot, PELICAN.motor_tau_s, "auto")
    assert same is pilot and backend.name == "python" and "no C compiler" in backend.reason
    with pytest.raises(ExportError, match="no C compiler"):
        compiled_pilot(pilot, PELICAN.motor_tau_s, "c")


def test_the_experiments_factory_flies_the_backend_it_is_given(model, can_build):
    f = DkmpcFactory(None, backend="c")
    pilot, backend = f.with_backend(H)
    assert backend.name == "c" and isinstance(pilot.controller, CController)
    assert pilot_motor_tau_s(model, PELICAN) == pytest.approx(PELICAN.motor_tau_s)
    py, pb = DkmpcFactory(None, backend="python").with_backend(H)
    assert pb.name == "python" and not isinstance(py.controller, CController)


def test_a_flight_records_the_backend_that_flew_it(model, can_build):
    from dkmpc.experiments.common import fly_pilot, start_on
    from dkmpc.plant.rotorpy_plant import RotorPyPlant
    from dkmpc.sim.metrics import metrics_dict
    from dkmpc.sim.references import circle

    ref = circle(1.0, 1.0, (0.0, 0.0, 1.5), duration_s=1.0)
    for mode in ("c", "python"):
        pilot, _ = compiled_pilot(_python(model), PELICAN.motor_tau_s, mode)
        res = fly_pilot(pilot, lambda: RotorPyPlant(PELICAN), ref, start_on(ref), seed=0, name="dkmpc")
        assert res.backend == mode and metrics_dict(res)["backend"] == mode


def test_sources_that_cannot_be_fetched_are_tried_once(model, monkeypatch):
    from dkmpc.export import backend as b

    calls = []

    def offline(*args, **kwargs):
        calls.append(1)
        raise ExportError("could not fetch daqp (offline)")

    monkeypatch.setattr(b, "daqp_sources", offline)
    monkeypatch.setattr(b, "_DAQP_FAILED", [])
    for _ in range(3):
        with pytest.raises(ExportError, match="offline"):
            b._daqp_root()
    assert calls == [1]


def test_the_cache_keeps_the_most_recently_used_pilots(tmp_path):
    import os

    from dkmpc.export.backend import prune_pilots

    for i in range(5):
        d = tmp_path / f"pilot{i}"
        d.mkdir()
        os.utime(d, (1000.0 + i, 1000.0 + i))  # pilot4 the most recent
    (tmp_path / ".build-x").mkdir()  # a build in progress stays
    removed = prune_pilots(tmp_path, 2)
    assert sorted(p.name for p in removed) == ["pilot0", "pilot1", "pilot2"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".build-x", "pilot3", "pilot4"]


def test_a_build_tuned_for_one_cpu_is_not_loaded_on_another(model, tmp_path, monkeypatch):
    """``-march=native`` builds run only on their CPU kind: the cache key holds the CPU (a shared home on a
    cluster of other CPUs gets one build per kind)."""
    from dkmpc.export import backend as b
    from dkmpc.export.c_export import controller_arrays
    from dkmpc.machine import cpu_identity

    consts, arrays = controller_arrays(_python(model).controller, PELICAN.motor_tau_s)
    here = b._digest(consts, arrays, "-O3 -march=native")
    assert b._digest(consts, arrays, "-O3 -march=native") == here  # the same machine: the same build
    fake = tmp_path / "cpuinfo"
    fake.write_text("model name\t: Other CPU\nflags\t\t: fpu sse2 avx2\n")
    assert "Other CPU" in cpu_identity(str(fake)) and "avx2" in cpu_identity(str(fake))
    monkeypatch.setattr(b, "cpu_identity", lambda: cpu_identity(str(fake)))
    assert b._digest(consts, arrays, "-O3 -march=native") != here
