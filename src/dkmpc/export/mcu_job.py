"""The ``--target cortex-m4f`` part of ``dkmpc export``: build for the STM32F405, replay in QEMU, compare.

:func:`mcu_export` adds the MCU harness to an export folder, cross-builds it
(where ``arm-none-eabi-gcc`` is found; ``--verify`` needs it) and reads its
flash and static RAM; with ``verify`` it replays the recorded flights of
:data:`dkmpc.export.verify.VERIFY_SCENARIOS` through the ELF in QEMU
(:func:`dkmpc.export.mcu.replay_mcu`) and through the double-precision
Python pilot, and reports the command differences, the instructions per step
and the RAM the run took (:func:`mcu_compare`).
"""

from __future__ import annotations

import shutil
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from dkmpc.control.base import Pilot
from dkmpc.control.presets import pilot_layers
from dkmpc.export.mcu import (
    FLASH_GOAL_BYTES,
    MAX_REL_DIFF_MCU,
    QEMU_MACHINE,
    RAM_GOAL_BYTES,
    STEP_GOAL_INSTRUCTIONS,
    build_mcu,
    elf_sizes,
    instructions,
    replay_mcu,
    write_mcu_files,
)
from dkmpc.export.replay import record_flight
from dkmpc.export.verify import C_STATUS, VERIFY_SCENARIOS, replay_python, stack_flights
from dkmpc.fileio import adopt_new_files
from dkmpc.plant.vehicle import Vehicle


def _version(cmd: str) -> str | None:
    """The first line of ``cmd --version`` (``None``: not found)."""
    if shutil.which(cmd) is None:
        return None
    run = subprocess.run([cmd, "--version"], capture_output=True, text=True, timeout=30)
    lines = run.stdout.strip().splitlines()
    return lines[0] if lines else None


def mcu_compare(run: dict, py: dict, u_min: np.ndarray, u_max: np.ndarray, static_ram_bytes: int) -> dict:
    """The report of a QEMU replay (:func:`dkmpc.export.mcu.read_replay_output`) against the Python pilot's
    replay of the same steps (:func:`dkmpc.export.verify.replay_python`).

    Returns:
        ``states``, ``max_abs_diff_rad_s``, ``max_rel_diff`` (over the widest command range),
        ``command_range_rad_s``, ``status_mismatches``, ``qp_steps``, ``qp_iterations_max``, ``fallback_steps``,
        ``step_instructions_median`` / ``_p99`` / ``_max`` (and the medians of the unconstrained and the DAQP
        steps), ``ram_bytes`` (static + heap + stack high-water) with its parts, ``daqp_trimmed_calls``.
    """
    diff = np.abs(np.asarray(run["u"]) - np.asarray(py["u"]))
    span = float(np.max(np.asarray(u_max) - np.asarray(u_min)))
    c_status = [C_STATUS.get(int(s), str(s)) for s in run["status"]]
    iters = np.asarray(run["iterations"])
    ins = instructions(run)
    qp = iters > 0
    return {
        "states": int(diff.shape[0]),
        "max_abs_diff_rad_s": float(diff.max()),
        "max_rel_diff": float(diff.max() / span),
        "command_range_rad_s": span,
        "status_mismatches": int(sum(a != b for a, b in zip(c_status, py["status"]))),
        "qp_steps": int(qp.sum()),
        "qp_iterations_max": int(iters.max()) if iters.size else 0,
        "fallback_steps": int(sum(s != "ok" for s in c_status)),
        "step_instructions_median": float(np.median(ins)),
        "step_instructions_p99": float(np.percentile(ins, 99)),
        "step_instructions_max": float(ins.max()),
        "step_instructions_median_unconstrained": float(np.median(ins[~qp])) if (~qp).any() else None,
        "step_instructions_median_qp": float(np.median(ins[qp])) if qp.any() else None,
        "ram_bytes": int(static_ram_bytes + run["heap_bytes"] + run["stack_bytes"]),
        "static_ram_bytes": int(static_ram_bytes),
        "heap_bytes": int(run["heap_bytes"]),
        "stack_bytes": int(run["stack_bytes"]),
        "stack_region_bytes": int(run["stack_region_bytes"]),
        "controller_state_bytes": int(run["state_bytes"]),
        "daqp_trimmed_calls": int(run["daqp_trimmed_calls"]),
    }


def mcu_disagreements(report: dict) -> list[str]:
    """What a cortex-m4f verify report says is wrong: commands past :data:`MAX_REL_DIFF_MCU` of the range,
    statuses that differ, a trimmed DAQP feature reached; empty when the float build agrees."""
    lines = []
    if report["max_rel_diff"] > MAX_REL_DIFF_MCU:
        lines.append(
            f"the cortex-m4f step's commands differ from the Python pilot's by up to {report['max_rel_diff']:.3g} "
            f"of the command range (at most {MAX_REL_DIFF_MCU:g} accepted) over {report['states']} states"
        )
    if report.get("status_mismatches"):
        lines.append(
            f"the cortex-m4f step's status differs from the Python pilot's on {report['status_mismatches']} states"
        )
    if report.get("daqp_trimmed_calls"):
        lines.append(f"the cortex-m4f build reached DAQP features it leaves out {report['daqp_trimmed_calls']} times")
    return lines


def short_of_goals(report: dict) -> list[str]:
    """The target's goals (flash, RAM, median instructions per step, agreement) a report misses, one line each."""
    out = []
    if report.get("flash_bytes", 0) > FLASH_GOAL_BYTES:
        out.append(f"flash {report['flash_bytes']} B > {FLASH_GOAL_BYTES} B")
    if report.get("ram_bytes", 0) > RAM_GOAL_BYTES:
        out.append(f"RAM {report['ram_bytes']} B > {RAM_GOAL_BYTES} B")
    med = report.get("step_instructions_median")
    if med is not None and med > STEP_GOAL_INSTRUCTIONS:
        out.append(f"median step {med:.0f} instructions > {STEP_GOAL_INSTRUCTIONS}")
    if report.get("max_rel_diff", 0.0) > MAX_REL_DIFF_MCU:
        out.append(f"max_rel_diff {report['max_rel_diff']:.3g} > {MAX_REL_DIFF_MCU:g}")
    return out


def mcu_export(
    out_dir: str | Path,
    make_pilot: Callable[[], Pilot],
    vehicle: Vehicle,
    *,
    verify: bool = False,
) -> dict:
    """Add the cortex-m4f build to the export in ``out_dir`` (written by :func:`dkmpc.export.c_export.export_c`
    for the pilot ``make_pilot`` gives, a new one each call); build it where the cross compiler is found (always
    with ``verify``) and, with ``verify``, replay the verify flights in QEMU against the Python pilot.

    Returns:
        ``files`` (added), ``built``, and once built ``flash_bytes``, ``static_ram_bytes``, ``compiler``;
        with ``verify`` also ``verify``: :func:`mcu_compare`'s report with ``scenarios``, ``qemu``, ``machine``.

    Raises:
        ExportError: ``verify`` without the toolchain or QEMU, a failed build, a failed replay.
    """
    files = write_mcu_files(out_dir)
    report: dict = {"target": "cortex-m4f", "mcu_files": files, "built": False}
    if not verify and shutil.which("arm-none-eabi-gcc") is None:
        return report
    started_s = time.time()
    elf = build_mcu(out_dir)
    adopt_new_files(out_dir, started_s)  # the objects, the map and the ELF the build made
    report.update(built=True, elf=str(elf), compiler=_version("arm-none-eabi-gcc"), **elf_sizes(elf))
    if not verify:
        return report
    recorder = make_pilot()
    ctrl = pilot_layers(recorder.controller).mpc
    with threadpool_limits(limits=1):
        flights = [record_flight(s, recorder, vehicle) for s in VERIFY_SCENARIOS]
        xs, refs = stack_flights(flights, ctrl.horizon)
        py = replay_python(make_pilot(), xs, refs)
    run = replay_mcu(elf, xs, refs)
    v = mcu_compare(run, py, ctrl.u_min, ctrl.u_max, report["static_ram_bytes"])
    v.update(scenarios=list(VERIFY_SCENARIOS), qemu=_version("qemu-system-arm"))
    v["machine"] = f"QEMU {QEMU_MACHINE} (STM32F405, Cortex-M4F), -icount shift=0: instructions, not cycles"
    report["verify"] = v
    report["short_of_goals"] = short_of_goals({**report, **v})
    return report
