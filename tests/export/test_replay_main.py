"""``replay_main``: the export's replay as a program on the target, built natively and cross-built for aarch64
(run under ``qemu-aarch64``), against the Python pilot on recorded states, keep-out spheres included."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from dkmpc.control.presets import preset_pilot
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.export.c_export import export_c
from dkmpc.export.daqp_source import ExportError, daqp_sources
from dkmpc.export.replay import record_flight
from dkmpc.export.verify import (
    compiler,
    read_replay_commands,
    replay_python,
    stack_flights,
    stack_obstacles,
    write_replay_steps,
)
from dkmpc.koopman.io import load_numpy_model
from dkmpc.plant.profiles import PELICAN

H = 6
C_STATUS = {0: "ok", 1: "fallback_shifted_plan", 2: "fallback_hover"}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    if compiler() is None or shutil.which("make") is None:
        pytest.skip("no C compiler or make on this machine")
    try:
        root = daqp_sources()
    except ExportError as exc:
        pytest.skip(f"DAQP's C sources are not available: {exc}")
    model = load_numpy_model(shipped_model_path())

    def pilot():
        return preset_pilot(model, H, "obstacles", PELICAN, motor_tau_s=PELICAN.motor_tau_s)

    out = tmp_path_factory.mktemp("export")
    export_c(pilot().controller, PELICAN.motor_tau_s, out, root)
    rec = pilot()
    flights = [record_flight("raw_steps", rec, PELICAN, max_steps=200), record_flight("avoid_head_on", rec, PELICAN)]
    xs, refs = stack_flights(flights, H)
    obstacles = stack_obstacles(flights, H)
    steps = write_replay_steps(out / "steps.bin", xs, refs, obstacles)
    return out, steps, xs.shape[0], replay_python(pilot(), xs, refs, obstacles)


def _run(out, steps, n, cmd_prefix, make_args):
    subprocess.run(["make", "-s", "-C", str(out), *make_args, "replay_main"], check=True, capture_output=True)
    res = subprocess.run([*cmd_prefix, str(out / "replay_main"), str(steps), str(out / "u.bin")], capture_output=True)
    assert res.returncode == 0, res.stderr
    return read_replay_commands(out / "u.bin", n)


def test_the_replay_program_flies_the_python_pilots_commands(exported):
    out, steps, n, py = exported
    u, status = _run(out, steps, n, [], [])
    assert [C_STATUS[int(s)] for s in status] == py["status"]
    np.testing.assert_allclose(u, py["u"], rtol=0, atol=1e-6)
    bad = subprocess.run([str(out / "replay_main"), str(out / "missing.bin"), str(out / "v.bin")], capture_output=True)
    assert bad.returncode == 1 and b"cannot read" in bad.stderr


def test_an_aarch64_cross_build_flies_the_same_commands(exported, tmp_path):
    cc, qemu = shutil.which("aarch64-linux-gnu-gcc"), shutil.which("qemu-aarch64")
    if cc is None or qemu is None:
        pytest.skip("no aarch64-linux-gnu-gcc and qemu-aarch64 here (Debian: gcc-aarch64-linux-gnu, qemu-user)")
    out, steps, n, py = exported
    arm = tmp_path / "arm"
    shutil.copytree(out, arm, ignore=shutil.ignore_patterns("*.o", "*.a", "*.so", "replay_main", "example"))
    flags = ["CC=" + cc, "CFLAGS=-std=c99 -O3 -mcpu=cortex-a72 -Wall", "LDFLAGS=-static"]
    u, status = _run(arm, steps, n, [qemu], flags)
    assert [C_STATUS[int(s)] for s in status] == py["status"]
    np.testing.assert_allclose(u, py["u"], rtol=0, atol=1e-6)
    head = (arm / "replay_main").read_bytes()[:20]
    assert head[:4] == b"\x7fELF" and int.from_bytes(head[18:20], "little") == 183  # EM_AARCH64: the cross build ran
