"""The cortex-m4f target: the STM32F405 build in single precision, replayed in QEMU against the Python pilot.

The file formats, the instruction calibration and the reports are checked on known bytes everywhere;
the build and the QEMU replay (the shipped model at H = 10, the first 300 steps of the raw steps, which
run DAQP on 27 of them) need arm-none-eabi-gcc, newlib and qemu-system-arm (``make mcu-tools``) and skip
with the reason without them.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

from dkmpc.control.presets import pilot_layers, preset_pilot
from dkmpc.experiments.setup import shipped_model_path
from dkmpc.export import mcu
from dkmpc.export.c_export import export_c
from dkmpc.export.daqp_source import ExportError, daqp_sources
from dkmpc.export.mcu import (
    DAQP_LEFT_OUT,
    FLASH_GOAL_BYTES,
    MAGIC,
    MCU_SOURCES,
    RAM_GOAL_BYTES,
    STEP_GOAL_INSTRUCTIONS,
    VERSION,
    build_mcu,
    elf_sizes,
    instructions,
    missing_tools,
    read_replay_output,
    replay_input,
    replay_mcu,
    write_mcu_files,
)
from dkmpc.export.mcu_job import mcu_compare, mcu_disagreements, short_of_goals
from dkmpc.export.replay import record_flight
from dkmpc.export.verify import replay_python, stack_flights
from dkmpc.koopman.io import load_numpy_model
from dkmpc.plant.profiles import PELICAN

H = 10


def _output(steps: int, u: np.ndarray, ticks: list[int], tail: list[int], flag: int = 0) -> bytes:
    """A harness output file (mcu/mcu_main.c's layout) of ``steps`` steps."""
    body = b"".join(
        np.asarray(u[k], "<f4").tobytes() + struct.pack("<iiI", 0, 2 if k == 1 else 0, ticks[k]) for k in range(steps)
    )
    return struct.pack("<4i", MAGIC, VERSION, flag, 4000) + body + struct.pack("<9I", *tail)


def test_replay_input_holds_each_state_then_its_window_as_float32():
    xs = np.arange(2 * 12, dtype=float).reshape(2, 12)
    refs = 100.0 + np.arange(2 * 3 * 12, dtype=float).reshape(2, 3, 12)
    data = replay_input(xs, refs)
    assert struct.unpack("<4i", data[:16]) == (MAGIC, VERSION, 2, 2)
    rows = np.frombuffer(data[16:], "<f4").reshape(2, 12 + 36)
    assert rows[1, 0] == 12.0 and rows[1, 11] == 23.0 and rows[1, 12] == 136.0 and rows[0, 47] == 135.0


def test_instructions_come_from_the_ticks_through_the_calibration_loop():
    # 168 MHz SysTick, 1 ns per instruction: 0.168 ticks an instruction; reading the counter costs 2 ticks
    tail = [2, round(0.168 * 2 * 1000) + 2, round(0.168 * 2 * 6000) + 2, 1000, 6000, 900, 5000, 16384, 0]
    ticks = [2 + 16800, 2 + 25200]
    run = read_replay_output(_output(2, np.ones((2, 4)), ticks, tail), 2)
    assert run["stack_bytes"] == 900 and run["heap_bytes"] == 5000 and run["state_bytes"] == 4000
    np.testing.assert_allclose(instructions(run), [100_000.0, 150_000.0])
    np.testing.assert_array_equal(run["iterations"], [0, 2])


def test_a_short_or_failed_replay_output_is_one_clear_error():
    tail = [0, 10, 20, 1, 2, 0, 0, 16384, 0]
    good = _output(2, np.ones((2, 4)), [5, 5], tail)
    with pytest.raises(ExportError, match="expected"):
        read_replay_output(good[:-4], 2)
    with pytest.raises(ExportError, match="no valid output"):
        read_replay_output(b"", 2)
    with pytest.raises(ExportError, match="DAQP exit flag -3"):
        read_replay_output(_output(2, np.ones((2, 4)), [5, 5], tail, flag=-3), 2)


def test_the_report_gives_the_differences_the_ram_and_what_misses_the_goals():
    tail = [0, 168, 336, 500, 1000, 700, 20_000, 16384, 0]
    u = np.array([[100.0, 200.0, 300.0, 400.0], [100.0, 200.0, 300.0, 400.0]])
    run = read_replay_output(_output(2, u, [16800, 33600], tail), 2)
    py = {"u": u + np.array([[0.0, 0.0, 0.0, 0.5], [0.0, 0.0, 0.0, 0.0]]), "status": ["ok", "ok"]}
    rep = mcu_compare(run, py, np.zeros(4), np.full(4, 1000.0), static_ram_bytes=10_000)
    assert rep["max_rel_diff"] == pytest.approx(0.5e-3) and rep["states"] == 2 and rep["qp_steps"] == 1
    assert rep["ram_bytes"] == 10_000 + 20_000 + 700
    assert rep["step_instructions_median"] == pytest.approx(150_000.0)
    assert rep["step_instructions_median_qp"] == pytest.approx(200_000.0)
    assert mcu_disagreements(rep) == []
    assert mcu_disagreements({**rep, "max_rel_diff": 2e-3, "status_mismatches": 1}) != []
    assert len(mcu_disagreements({**rep, "max_rel_diff": 2e-3, "status_mismatches": 1})) == 2
    assert short_of_goals({**rep, "flash_bytes": 100_000}) == []
    missed = short_of_goals({**rep, "flash_bytes": FLASH_GOAL_BYTES + 1, "step_instructions_median": 2e5})
    assert len(missed) == 2 and missed[0].startswith("flash") and "median step" in missed[1]


def test_the_mcu_files_leave_out_the_trimmed_daqp_sources(tmp_path):
    files = write_mcu_files(tmp_path)
    assert sorted(files) == sorted([f"mcu/{n}" for n in MCU_SOURCES] + ["Makefile.mcu"])
    make = (tmp_path / "Makefile.mcu").read_text()
    for name in DAQP_LEFT_OUT:
        assert f"daqp/src/{name}" in make
    assert "-DDAQP_SINGLE_PRECISION" in make and "-mfpu=fpv4-sp-d16" in make


def test_missing_cross_tools_are_one_line_naming_the_packages(tmp_path, monkeypatch):
    monkeypatch.setattr(mcu.shutil, "which", lambda name: None)
    assert "arm-none-eabi-gcc" in missing_tools()
    with pytest.raises(ExportError, match="gcc-arm-none-eabi") as err:
        build_mcu(tmp_path)
    assert "\n" not in str(err.value)
    with pytest.raises(ExportError, match="qemu-system-arm"):
        replay_mcu(tmp_path / "x.elf", np.zeros((1, 12)), np.zeros((1, H + 1, 12)))


def test_cli_target_cortex_m4f_checks_the_float_tolerance_and_exits_3(monkeypatch, tmp_path, capsys):
    import json

    from dkmpc.cli import main
    from dkmpc.export import job

    report = {"states": 600, "max_rel_diff": 5e-3, "status_mismatches": 0, "daqp_trimmed_calls": 0}
    seen = {}

    def fake_export(model, horizon, out, *, preset, verify, daqp_src, target):
        seen["target"] = target
        return {"horizon": horizon, "preset": preset, "out": str(out), "built": True, "verify": report}

    monkeypatch.setattr(job, "run_export", fake_export)
    model = tmp_path / "m.safetensors"
    model.write_bytes(b"")
    argv = ["export", "--model", str(model), "--horizon", "10", "--out", str(tmp_path / "c"), "--verify", "--json"]
    assert main([*argv, "--target", "cortex-m4f"]) == 3
    captured = capsys.readouterr()
    assert seen["target"] == "cortex-m4f" and json.loads(captured.out)["agrees"] is False
    assert captured.err.count("error: ") == 1 and "0.005 of the command range" in captured.err
    report["max_rel_diff"] = 5e-4  # within the float build's 1e-3: agrees (the host's 1e-6 rad/s is not asked)
    assert main([*argv, "--target", "cortex-m4f", "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["agrees"] is True


def test_without_a_cross_compiler_the_export_writes_the_mcu_files_unbuilt(tmp_path, monkeypatch):
    from dkmpc.export import mcu_job

    monkeypatch.setattr(mcu_job.shutil, "which", lambda name: None)  # shutil's own: no program is found
    rep = mcu_job.mcu_export(tmp_path, lambda: None, PELICAN)  # type: ignore[arg-type]
    assert rep["built"] is False and (tmp_path / "Makefile.mcu").is_file() and (tmp_path / "mcu/mcu_main.c").is_file()
    with pytest.raises(ExportError, match="gcc-arm-none-eabi"):  # --verify needs the build
        mcu_job.mcu_export(tmp_path, lambda: None, PELICAN, verify=True)  # type: ignore[arg-type]


# --- the build and the replay in QEMU (need the toolchain) ---


@pytest.fixture(scope="module")
def mcu_build(tmp_path_factory):
    if missing_tools():
        pytest.skip(f"the cortex-m4f toolchain is not installed ({', '.join(missing_tools())}; make mcu-tools)")
    try:
        root = daqp_sources()
    except ExportError as exc:
        pytest.skip(f"DAQP's C sources are not available: {exc}")
    model = load_numpy_model(shipped_model_path())
    out = tmp_path_factory.mktemp("mcu")
    export_c(_flown(model).controller, PELICAN.motor_tau_s, out, root)  # the whole pilot as flown
    write_mcu_files(out)
    return model, build_mcu(out)


def _flown(model):
    return preset_pilot(model, H, "default", PELICAN, motor_tau_s=PELICAN.motor_tau_s)


@pytest.fixture(scope="module")
def mcu_replay(mcu_build):
    model, elf = mcu_build
    pilot = _flown(model)
    flights = [record_flight("raw_steps", pilot, PELICAN, max_steps=300)]
    flights.append(record_flight("wind_circle", pilot, PELICAN, max_steps=200))  # the observer and integral move
    xs, refs = stack_flights(flights, H)
    py = replay_python(_flown(model), xs, refs)
    return replay_mcu(elf, xs, refs), py, pilot_layers(pilot.controller).mpc


def test_the_float_build_fits_the_flight_mcu(mcu_build, mcu_replay):
    sizes = elf_sizes(mcu_build[1])
    run, py, ctrl = mcu_replay
    rep = mcu_compare(run, py, ctrl.u_min, ctrl.u_max, sizes["static_ram_bytes"])  # type: ignore[attr-defined]
    assert sizes["flash_bytes"] <= FLASH_GOAL_BYTES
    assert 0 < run["stack_bytes"] < run["stack_region_bytes"]  # the paint was found, and not all overwritten
    assert run["heap_bytes"] > 0  # DAQP's workspace
    assert rep["ram_bytes"] <= RAM_GOAL_BYTES
    assert rep["step_instructions_median_unconstrained"] <= STEP_GOAL_INSTRUCTIONS
    # the ARM register panels are in use: 119,623 here with arm-none-eabi-gcc 12.2 (plain loops: about 146,000)
    assert rep["step_instructions_median_unconstrained"] <= 135_000


def test_the_float_step_flies_the_python_pilots_commands_in_qemu(mcu_replay):
    run, py, ctrl = mcu_replay
    rep = mcu_compare(run, py, ctrl.u_min, ctrl.u_max, 0)  # type: ignore[attr-defined]
    assert rep["states"] == 500
    assert rep["qp_steps"] > 20  # the raw steps' soft limits ran DAQP in float
    assert rep["status_mismatches"] == 0 and rep["daqp_trimmed_calls"] == 0
    assert rep["max_rel_diff"] <= 1e-3
    assert rep["max_rel_diff"] > 0.0  # float, not double: the build did drop to single precision


def test_systick_counts_a_168_mhz_clock_one_instruction_a_nanosecond(mcu_replay):
    run = mcu_replay[0]
    per = (run["ticks_long"] - run["ticks_short"]) / (2.0 * (run["spin_long"] - run["spin_short"]))
    assert per == pytest.approx(0.168, abs=1e-4)


def test_steps_for_another_horizon_stop_the_harness_with_a_clear_error(mcu_build):
    with pytest.raises(ExportError, match="status 3: the steps' file is not for this build"):
        replay_mcu(mcu_build[1], np.zeros((2, 12)), np.zeros((2, H, 12)))  # H rows: a window of H - 1
