"""The export job behind ``dkmpc export``: write the C controller of a model and preset, optionally verify it."""

from __future__ import annotations

import os
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from dkmpc.control.base import Pilot
from dkmpc.control.presets import pilot_layers, preset_pilot
from dkmpc.export.c_export import PARTS, export_c
from dkmpc.export.daqp_source import DAQP_VERSION, daqp_sources
from dkmpc.export.mcu import MCU_TARGET
from dkmpc.export.mcu_job import mcu_export
from dkmpc.export.replay import record_flight
from dkmpc.export.verify import (
    VERIFY_ROUNDS,
    build,
    compare,
    compiler,
    make_cflags,
    over_rounds,
    replay_c,
    replay_python,
    stack_flights,
    stack_obstacles,
    verify_scenarios,
)
from dkmpc.fileio import adopt_new_files
from dkmpc.koopman.io import load_numpy_model
from dkmpc.machine import machine_facts
from dkmpc.plant.profiles import PELICAN


def run_export(
    model_path: str | os.PathLike,
    horizon: int,
    out_dir: str | Path,
    *,
    preset: str = "default",
    verify: bool = False,
    daqp_src: str | os.PathLike | None = None,
    target: str = "host",
) -> dict:
    """Export DK-MPC (``preset`` at ``horizon`` on the model file) as C into ``out_dir``; with ``verify``
    build it and replay the verify flights through C and Python. ``target`` ``"cortex-m4f"``: the export gets the
    STM32F405 build too, and ``verify`` replays that in QEMU instead (:func:`dkmpc.export.mcu_job.mcu_export`).

    Returns:
        ``{"out", "files", "horizon", "preset", "daqp_version", "covers", "sizes"}`` and, with ``verify``,
        the report of :func:`dkmpc.export.verify.compare` (``max_abs_diff_rad_s``, ``c_median_us``, ...).

    Raises:
        ExportError: sources, compiler or build missing, or a controller the export does not cover.
    """
    model = load_numpy_model(model_path)
    vehicle = model.vehicle.vehicle if model.vehicle is not None else PELICAN
    tau = model.vehicle.motor_tau_s if model.vehicle is not None else vehicle.motor_tau_s

    def flown() -> Pilot:
        """A new pilot as the experiments fly ``preset``: the Python reference."""
        return preset_pilot(model, horizon, preset, vehicle, motor_tau_s=tau)

    root = daqp_sources(daqp_src)
    desc = {"model": str(model_path), "preset": preset, "vehicle": vehicle.name}
    exported = export_c(flown().controller, tau, out_dir, root, description=desc)
    report: dict = {
        "out": str(Path(out_dir)),
        "files": list(exported.files),
        "horizon": int(horizon),
        "preset": preset,
        "daqp_version": DAQP_VERSION,
        "covers": exported.covers,
        "not_covered": [p for p in PARTS if p not in exported.covers],  # parts this pilot does not have
        "sizes": exported.sizes,
    }
    if target == MCU_TARGET:
        return {**report, **mcu_export(out_dir, flown, vehicle, verify=verify)}
    if not verify:
        return report
    report["machine"] = machine_facts()  # what the timings ran on (docs/RESULTS.md heads its table with it)
    started_s = time.time()
    lib = build(out_dir, "replay")  # the Makefile's own flags: what a user's `make` gives
    adopt_new_files(out_dir, started_s)  # the objects and library the build made are this run's files
    recorder = flown()
    with threadpool_limits(limits=1):  # one BLAS thread: what the control hot path runs with
        scenarios = verify_scenarios(int(exported.sizes.get("ko_slots", 0)))
        flights = [record_flight(s, recorder, vehicle) for s in scenarios]
        xs, refs = stack_flights(flights, horizon)
        obstacles = stack_obstacles(flights, horizon)
        pilot = flown()
        ctrl = pilot_layers(recorder.controller).mpc
        rounds = []
        for _ in range(VERIFY_ROUNDS):  # in turn, so that a slow phase of the machine falls on both
            c = replay_c(lib, xs, refs, obstacles)
            rounds.append(compare(c, replay_python(pilot, xs, refs, obstacles), ctrl.u_min, ctrl.u_max))
    report["verify"] = {"scenarios": list(scenarios), "compiler": compiler(), "cflags": make_cflags(out_dir)}
    report["verify"].update(over_rounds(rounds))
    return report
