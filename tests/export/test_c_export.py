"""The exported C controller gives the Python pilot's commands on recorded closed-loop states.

Built in the test with the system compiler (skipped without one, or without DAQP's sources and no
way to fetch them); the shipped model at a short horizon keeps it quick and exercises every part
the export covers (rotor observer, integral action, disturbance observer, rotor feed-forward,
governor, heading frame, trig inputs, thrust observables, MLP, soft limits through DAQP).
"""

from __future__ import annotations

import io
import json
import shutil
import tarfile
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from dkmpc.cli import main
from dkmpc.control.base import Measurement
from dkmpc.control.dkmpc.latent_mpc import LatentMPC
from dkmpc.control.dkmpc.qp import FixedHessianQP
from dkmpc.control.presets import dkmpc_config, dkmpc_pilot, pilot_layers, preset_pilot
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.export import daqp_source
from dkmpc.export.c_export import PARTS, controller_arrays, export_c
from dkmpc.export.c_layout import PANEL_BLOCKS, panels, row_starts
from dkmpc.export.daqp_source import ExportError, daqp_sources
from dkmpc.export.replay import record_flight
from dkmpc.export.verify import build, compare, compiler, over_rounds, replay_c, replay_python, stack_flights
from dkmpc.koopman.io import load_numpy_model
from dkmpc.plant.profiles import PELICAN

H = 5
#: Soft limits the recorded flights press (the preset's envelope is wider than the 3 m/s circle asks), so
#: DAQP runs in C on many steps.
TIGHT = {"state_abs_max": {"roll": 0.35, "pitch": 0.35, "vx": 1.5, "vy": 1.5, "vz": 1.0}}


@pytest.fixture(scope="module")
def daqp_root():
    try:
        return daqp_sources()
    except ExportError as exc:
        pytest.skip(f"DAQP's C sources are not available: {exc}")


@pytest.fixture(scope="module")
def model():
    return load_numpy_model(shipped_model_path())


def _flown(model, overrides=None):
    """The pilot as the experiments fly the preset (integral action, disturbance observer, rotor feed-forward)."""
    return preset_pilot(model, H, "default", PELICAN, {**TIGHT, **(overrides or {})}, PELICAN.motor_tau_s)


def _rel_diff(c, pilot, xs, refs) -> float:
    mpc = pilot_layers(pilot.controller).mpc
    return compare(c, replay_python(pilot, xs, refs), mpc.u_min, mpc.u_max)["max_rel_diff"]


@pytest.fixture(scope="module")
def built(tmp_path_factory, daqp_root, model):
    if compiler() is None or shutil.which("make") is None:
        pytest.skip("no C compiler or make on this machine")
    out = tmp_path_factory.mktemp("export")
    exported = export_c(_flown(model).controller, PELICAN.motor_tau_s, out, daqp_root)
    assert exported.covers == [p for p in PARTS if p != "obstacles"]  # the default preset has no obstacle slots
    return out, build(out, "replay")


@pytest.fixture(scope="module")
def states(model, built):
    pilot = _flown(model)
    flights = [record_flight("raw_steps", pilot, PELICAN, max_steps=450), record_flight("fast_circle", pilot, PELICAN)]
    flights.append(record_flight("wind_circle", pilot, PELICAN, max_steps=500))
    return stack_flights(flights, H)


def test_c_pilot_equals_the_python_pilot_on_recorded_states(model, built, states):
    """The whole pilot as flown (integral action, disturbance observer, rotor feed-forward around the step)."""
    _, lib = built
    xs, refs = states
    c = replay_c(lib, xs, refs)
    pilot = _flown(model)
    mpc = pilot_layers(pilot.controller).mpc
    report = compare(c, replay_python(pilot, xs, refs), mpc.u_min, mpc.u_max)
    assert report["states"] >= 1000
    assert report["qp_steps"] > 100  # the constrained steps ran DAQP in C
    assert report["status_mismatches"] == 0
    assert report["max_rel_diff"] <= 1e-9
    assert report["step_heap_allocations"] == 0
    # negative controls: a different input weight is a different controller, and the comparison sees it; so
    # is the step without the wrappers (on the wind's states their integral and estimate are far from zero)
    assert _rel_diff(c, _flown(model, {"r_input": 1.0}), xs, refs) > 1e-3
    bare = dkmpc_pilot(model, dkmpc_config(model, H, "default", overrides=TIGHT), PELICAN.motor_tau_s)
    assert _rel_diff(c, bare, xs, refs) > 1e-3
    for part in ("integral", "observer"):  # each wrapper alone matters too
        assert _rel_diff(c, _without(model, part), xs, refs) > 1e-4


def _without(model, part):
    kw = {"integral": False} if part == "integral" else {"observer": False}
    return preset_pilot(model, H, "default", PELICAN, TIGHT, PELICAN.motor_tau_s, **kw)


def test_the_bare_step_exports_without_the_wrappers(model, daqp_root, tmp_path, states):
    if compiler() is None or shutil.which("make") is None:
        pytest.skip("no C compiler or make on this machine")
    cfg = dkmpc_config(model, H, "default", overrides=TIGHT)
    exported = export_c(LatentMPC(model, cfg), PELICAN.motor_tau_s, tmp_path, daqp_root)
    assert not {"feedforward", "disturbance_observer", "integral"} & set(exported.covers)
    assert {"encoder", "qp", "fallbacks"} <= set(exported.covers)
    xs, refs = states
    c = replay_c(build(tmp_path, "replay"), xs, refs)
    assert _rel_diff(c, dkmpc_pilot(model, cfg, PELICAN.motor_tau_s), xs, refs) <= 1e-9


def test_a_reset_pilot_replays_as_a_fresh_one(model, built, states, monkeypatch):
    xs, refs = states
    pilot = _flown(model)
    first = replay_python(pilot, xs, refs)["u"]
    np.testing.assert_array_equal(replay_python(pilot, xs, refs)["u"], first)  # reset inside the replay
    # negative control: a reset that keeps DAQP's working set replays the constrained steps otherwise
    monkeypatch.setattr(FixedHessianQP, "reset", lambda self: None)
    assert np.abs(replay_python(pilot, xs, refs)["u"] - first).max() > 0.0


def test_verify_rounds_report_the_median_of_each_time():
    base = {"states": 10, "max_abs_diff_rad_s": 1e-9, "c_median_unconstrained_us": None, "c_median_qp_us": 5.0}
    times = dict.fromkeys(("c_p99_us", "c_max_us", "python_p99_us", "python_max_us"), 0.0)
    times.update(c_cpu_p99_us=0.0, python_cpu_p99_us=0.0)
    rounds = [
        {**base, **times, "c_median_us": c, "python_median_us": p, "python_over_c": p / c}
        for c, p in ((10.0, 40.0), (30.0, 50.0), (20.0, 90.0))
    ]
    out = over_rounds(rounds)
    assert (out["c_median_us"], out["python_median_us"], out["rounds"]) == (20.0, 50.0, 3)
    assert out["python_over_c"] == 2.5 and out["c_median_unconstrained_us"] is None
    with pytest.raises(ExportError, match="max_abs_diff_rad_s"):
        over_rounds([rounds[0], {**rounds[1], "max_abs_diff_rad_s": 2e-9}])


def test_panels_hold_each_block_of_eight_rows_column_after_column():
    a = np.arange(1.0, 1.0 + 70 * 3).reshape(70, 3)  # 9 blocks of 8 rows (the last padded): panels of 4, 4, 1
    p = panels(a)
    assert PANEL_BLOCKS == 4 and p.size == 72 * 3
    np.testing.assert_array_equal(p[:32], a[:32, 0])  # the first panel's first column: rows 0..31
    np.testing.assert_array_equal(p[32:64], a[:32, 1])
    np.testing.assert_array_equal(p[96:128], a[32:64, 0])  # the second panel
    np.testing.assert_array_equal(p[192:200], [*a[64:70, 0], 0.0, 0.0])  # the last: one block, zero padded
    np.testing.assert_array_equal(p[208:216], [*a[64:70, 2], 0.0, 0.0])
    assert set(p[p != 0.0]) == set(a.reshape(-1))  # every number once, nothing else but the padding


def test_row_starts_give_the_first_row_a_group_of_columns_reaches():
    a = np.zeros((6, 9))
    a[5, 0] = a[2, 3] = 1.0  # group 0 (columns 0..3): from row 2
    a[4, 6] = 1.0  # group 1 (4..7): row 4; group 2 (column 8): none, so all rows are skipped
    np.testing.assert_array_equal(row_starts(a), [2, 4, 6])
    np.testing.assert_array_equal(row_starts(np.ones((3, 4))), [0])


def test_k_and_m_keep_only_the_entries_of_v_they_read(model):
    """The shipped preset weighs no roll or pitch reference and no previous input: K's and M's columns for
    them are zero, and the export leaves them (and the disturbance's, without an observer) out of the products."""
    ctrl = dkmpc_pilot(model, dkmpc_config(model, H, "default"), PELICAN.motor_tau_s).controller
    consts, arrays = controller_arrays(ctrl, PELICAN.motor_tau_s)
    lean = ctrl.step_data  # type: ignore[attr-defined]
    vcols = arrays["dk_vcols"][0]
    dist = np.arange(lean.K.shape[1])[lean.dist]
    assert dist.size > 0 and not np.intersect1d(dist, vcols).size  # the disturbance's: the C step has none
    dropped = np.setdiff1d(np.setdiff1d(np.arange(lean.K.shape[1]), vcols), dist)
    assert consts["DKMPC_NVC"] == vcols.size and dropped.size >= 2 * (H - 1)  # roll and pitch at every stage
    assert not np.any(lean.K[:, dropped]) and not np.any(lean.M[:, dropped])
    assert np.all(np.any(lean.K[:, vcols] != 0.0, axis=0) | np.any(lean.M[:, vcols] != 0.0, axis=0))
    np.testing.assert_array_equal(arrays["dk_K"][0], panels(lean.K[:, vcols]))


def _cpu_has(flag: str) -> bool:
    try:
        return flag in Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False


@pytest.mark.parametrize(
    "cflags",
    [
        # plain loops, for compilers without GCC's vector extension
        "-std=c99 -O2 -Wall -DDKMPC_PORTABLE",
        # an AVX2 target without AVX-512: 4-wide vectors, summed in another order than the 8-wide ones
        pytest.param(
            "-std=c99 -O3 -march=haswell -ffp-contract=fast -Wall",
            marks=pytest.mark.skipif(
                not (_cpu_has("avx2") and _cpu_has("fma")), reason="the AVX2 build runs on an AVX2 CPU only"
            ),
        ),
    ],
    ids=["portable", "avx2"],
)
def test_another_build_of_the_c_step_gives_the_same_commands(cflags, built, states, tmp_path, monkeypatch):
    out, lib = built
    xs, refs = states
    shutil.copytree(out, tmp_path / "b", ignore=shutil.ignore_patterns("*.o", "*.a", "*.so", "example"))
    monkeypatch.setenv("CFLAGS", cflags)
    other = replay_c(build(tmp_path / "b", "replay", host_tuned=True), xs, refs)
    vector = replay_c(lib, xs, refs)
    assert np.abs(other["u"] - vector["u"]).max() <= 1e-7
    np.testing.assert_array_equal(other["status"], vector["status"])


def test_daqp_is_compiled_for_the_controllers_target(built):
    import subprocess

    out, _ = built

    def daqp_line(*args: str) -> str:
        run = subprocess.run(
            ["make", "-n", "-B", "-C", str(out), *args, "daqp/src/api.o"], capture_output=True, text=True
        )
        return run.stdout

    assert "-mcpu=cortex-a72" in daqp_line("CFLAGS=-std=c99 -O2 -mcpu=cortex-a72")  # a cross build's target
    assert "-march" not in daqp_line("CFLAGS=-std=c99 -O2")  # none named: the compiler's own
    assert "-fassociative-math" in daqp_line()  # DAQP's own flags stay
    assert "-march=x86-64" in daqp_line("DAQP_FLAGS=-O1 -march=x86-64")  # and can be given


def test_example_program_builds_and_runs(built):
    import subprocess

    out, _ = built
    build(out, "example")
    run = subprocess.run([str(out / "example")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "status 0" in run.stdout


def test_uncovered_controllers_are_refused(model, tmp_path, daqp_root):
    latent = dkmpc_config(model, H, "default", overrides={"q_latent": (1.0,)})  # stage cost on latents
    with pytest.raises(ExportError, match="covers"):
        export_c(LatentMPC(model, latent), PELICAN.motor_tau_s, tmp_path, daqp_root)


def test_daqp_sources_are_checked(tmp_path, monkeypatch):
    with pytest.raises(ExportError, match="csrc"):
        daqp_sources(tmp_path)
    fake = tmp_path / f"daqp-{daqp_source.DAQP_VERSION}.tar.gz"
    with tarfile.open(fake, "w:gz") as tar:
        data = b"not daqp"
        info = tarfile.TarInfo("daqp/README")
        info.size = len(data)
        tar.addfile(info, io.BytesIO(data))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with pytest.raises(ExportError, match="SHA-256"):
        daqp_sources(fake)
    with pytest.raises(ExportError, match="not in"):
        daqp_sources(fetch=False)


def test_cli_export_writes_and_refuses_to_overwrite(tmp_path, daqp_root):
    out = tmp_path / "c"
    argv = ["export", "--model", str(shipped_model_path()), "--horizon", "3", "--out", str(out), "--json"]
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main([*argv, "--daqp-src", str(daqp_root)]) == 0
    rep = json.loads(buf.getvalue())
    assert rep["horizon"] == 3 and rep["sizes"]["nu"] == 12
    for name in ("dkmpc_controller.h", "dkmpc_controller.c", "dkmpc_data.c", "Makefile", "example.c", "daqp/LICENSE"):
        assert (out / name).is_file()
    assert np.isclose(json.loads((out / "export.json").read_text())["sizes"]["h"], 3)
    assert main([*argv, "--daqp-src", str(daqp_root)]) == 2  # an earlier export: --force needed
    with redirect_stdout(io.StringIO()):
        assert main([*argv, "--daqp-src", str(daqp_root), "--force"]) == 0


def test_c_controller_through_ctypes_flies_as_a_pilot(model, built, states):
    from dkmpc.control.base import Pilot
    from dkmpc.export.c_controller import load

    out, lib = built
    xs, refs = states
    ctrl = load(out, model.dt_s)
    assert ctrl.horizon == H and ctrl.state_dim == 12
    c = replay_c(lib, xs, refs)
    py = replay_python(Pilot(ctrl), xs, refs)
    np.testing.assert_array_equal(py["u"], c["u"])  # the same compiled step, called from Python
    # the C step's prediction is the Python controller's, on the steps both solved (negative control: the
    # prediction of the step before is not)
    ctrl.reset()
    pilot = _flown(model)
    pilot.controller.reset()
    pilot.estimator.reset()
    compared, previous = 0, None
    mpc = pilot_layers(pilot.controller).mpc
    c0, p0 = ctrl.solve_counts, dict(mpc.solve_counts)
    for k in range(120):
        res = pilot.controller.compute(pilot.estimator.estimate(Measurement(xs[k])), refs[k])
        pilot.estimator.update(res.u)
        c_res = ctrl.compute(xs[k], refs[k])
        pred = ctrl.predicted_x()
        assert pred.shape == (H + 1, 12)
        if str(res.status) == str(c_res.status) == "ok":
            np.testing.assert_allclose(pred, res.predicted_x, rtol=0, atol=1e-9)
            if previous is not None and k % 20 == 0:
                assert np.abs(previous - res.predicted_x).max() > 1e-6
            compared += 1
        previous = pred
    assert compared >= 100
    # the same steps ran DAQP in C and in Python
    dc, dp = ({k: n[k] - n0[k] for k in n0} for n, n0 in ((ctrl.solve_counts, c0), (mpc.solve_counts, p0)))
    assert dc == dp and dc["qp"] + dc["unconstrained"] == 120
    ctrl.reset()
    a = ctrl.compute(xs[0], refs[0]).u
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.compute(xs[0], refs[0]).u, a)
    with pytest.raises(Exception, match="expected"):
        ctrl.compute(xs[0], refs[0][:-1])


@pytest.mark.parametrize("activation", ["tanh", "relu", "elu"])
def test_a_world_frame_12_state_model_exports_too(tmp_path, daqp_root, activation):
    """The other branches of the C step: no observer, no heading frame, no thrust observables, one hidden
    layer of each activation the C step has (tanh vectorised, the others one call per unit)."""
    if compiler() is None or shutil.which("make") is None:
        pytest.skip("no C compiler or make on this machine")
    from dataclasses import replace

    from dkmpc.koopman.linearized import linearized_koopman

    small = replace(
        linearized_koopman(PELICAN, rotor_states=False, n_features=4, hidden=(8,), seed=1), activation=activation
    )
    assert not small.heading_frame and small.state_dim == 12
    cfg = dkmpc_config(small, 4, "default")
    export_c(LatentMPC(small, cfg), PELICAN.motor_tau_s, tmp_path, daqp_root)
    lib = build(tmp_path, "replay")
    pilot = dkmpc_pilot(small, cfg, PELICAN.motor_tau_s)
    xs, refs = stack_flights([record_flight("raw_steps", pilot, PELICAN, max_steps=300)], 4)
    c, py = replay_c(lib, xs, refs), replay_python(dkmpc_pilot(small, cfg, PELICAN.motor_tau_s), xs, refs)
    report = compare(c, py, pilot.controller.u_min, pilot.controller.u_max)  # type: ignore[attr-defined]
    assert report["status_mismatches"] == 0 and report["max_rel_diff"] <= 1e-9


def test_unreachable_pypi_is_one_clear_line(tmp_path, monkeypatch, capsys):
    import subprocess

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "empty-cache"))

    def offline(cmd, **kw):
        return subprocess.CompletedProcess(cmd, 1, "", "WARNING: retrying\nERROR: No matching distribution for daqp")

    monkeypatch.setattr(daqp_source.subprocess, "run", offline)
    with pytest.raises(ExportError, match=r"could not fetch daqp==0\.11\.0.*No matching distribution.*--daqp-src"):
        daqp_sources()
    argv = ["export", "--model", str(shipped_model_path()), "--horizon", "3", "--out", str(tmp_path / "c")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dkmpc: error: could not fetch")


def test_host_flags_come_from_cflags_where_it_is_set(monkeypatch):
    from dkmpc.export.verify import HOST_CFLAGS, HOST_CFLAGS_WIDE, compiler, host_cflags

    monkeypatch.setenv("CFLAGS", "-std=c99 -O1")
    assert host_cflags() == "-std=c99 -O1"
    monkeypatch.delenv("CFLAGS")
    if compiler() is None:
        pytest.skip("no C compiler")
    assert host_cflags() in (HOST_CFLAGS_WIDE, HOST_CFLAGS, None)  # None only where it refuses -march=native
    # a flag the compiler refuses is not handed on
    monkeypatch.setattr("dkmpc.export.verify.HOST_CFLAGS_WIDE", HOST_CFLAGS + " -mno-such-flag-dkmpc")
    assert host_cflags() in (HOST_CFLAGS, None)


def test_cli_export_verify_reports_the_differences_and_the_step_times(tmp_path, daqp_root):
    if compiler() is None or shutil.which("make") is None:
        pytest.skip("no C compiler or make on this machine")
    argv = ["export", "--model", str(shipped_model_path()), "--horizon", "3", "--out", str(tmp_path / "c")]
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main([*argv, "--verify", "--json", "--daqp-src", str(daqp_root)]) == 0
    rep = json.loads(buf.getvalue())
    assert rep["states"] >= 1000 and rep["qp_steps"] > 0 and rep["status_mismatches"] == 0
    assert rep["max_rel_diff"] <= 1e-6
    for key in ("c_median_us", "c_p99_us", "python_median_us"):
        assert rep[key] > 0
    assert rep["python_over_c"] == pytest.approx(rep["python_median_us"] / rep["c_median_us"])


def test_verify_says_where_the_c_step_disagrees_and_the_command_exits_3(monkeypatch, tmp_path, capsys):
    import json

    from dkmpc.cli import main
    from dkmpc.export import job
    from dkmpc.export.verify import MAX_DIFF_RAD_S, disagreements

    agree = {"states": 1000, "max_abs_diff_rad_s": 1e-9, "status_mismatches": 0}
    assert disagreements(agree) == []
    far = {**agree, "max_abs_diff_rad_s": 10 * MAX_DIFF_RAD_S, "status_mismatches": 2}
    assert len(disagreements(far)) == 2 and "1e-05 rad/s" in disagreements(far)[0]

    def fake_export(model, horizon, out, *, preset, verify, daqp_src):
        return {"horizon": horizon, "preset": preset, "out": str(out), "verify": far}

    monkeypatch.setattr(job, "run_export", fake_export)
    model = tmp_path / "m.safetensors"
    model.write_bytes(b"")
    argv = ["export", "--model", str(model), "--horizon", "5", "--out", str(tmp_path / "c"), "--verify", "--json"]
    assert main(argv) == 3
    captured = capsys.readouterr()
    assert json.loads(captured.out)["agrees"] is False and captured.err.count("error: ") == 2
    far.update(agree)  # the negative control: an agreeing report exits 0
    assert main([*argv, "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["agrees"] is True


def test_a_pilot_without_soft_limits_exports_too(model, daqp_root, tmp_path):
    """The ``plain`` preset has no state box: no box rows in C (an export of it used to fail on the empty rows)."""
    if compiler() is None or shutil.which("make") is None:
        pytest.skip("no C compiler or make on this machine")
    pilot = preset_pilot(model, 4, "plain", PELICAN, motor_tau_s=PELICAN.motor_tau_s)
    exported = export_c(pilot.controller, PELICAN.motor_tau_s, tmp_path, daqp_root)
    assert "soft_constraints" not in exported.covers and exported.sizes["m"] == 0
    xs, refs = stack_flights([record_flight("raw_steps", pilot, PELICAN, max_steps=200)], 4)
    c = replay_c(build(tmp_path, "replay"), xs, refs)
    assert _rel_diff(c, preset_pilot(model, 4, "plain", PELICAN, motor_tau_s=PELICAN.motor_tau_s), xs, refs) <= 1e-9
