"""``dkmpc export``: DK-MPC as a self-contained C99 controller (header, sources, Makefile, example)."""

from __future__ import annotations

import argparse
import json
import sys

from dkmpc.cli import args as a
from dkmpc.cli.outputs import claim_output
from dkmpc.control.presets import PRESETS
from dkmpc.export.mcu import TARGETS

#: The exit status of an export whose C step disagrees with the Python pilot (``--verify``).
EXIT_DISAGREES = 3


def _export(args: argparse.Namespace) -> int:
    from dkmpc.export.c_export import EXPORT_PATTERNS
    from dkmpc.export.job import run_export
    from dkmpc.export.mcu import MCU_PATTERNS, MCU_TARGET
    from dkmpc.export.mcu_job import mcu_disagreements
    from dkmpc.export.verify import disagreements

    mcu = args.target == MCU_TARGET
    patterns = (*EXPORT_PATTERNS, *MCU_PATTERNS) if mcu else EXPORT_PATTERNS
    out = claim_output(args.out, inputs=[args.model, args.daqp_src], force=args.force, folder_patterns=patterns)
    more = {"target": args.target} if mcu else {}  # the host export's call as before
    report = run_export(
        args.model, args.horizon, out, preset=args.preset, verify=args.verify, daqp_src=args.daqp_src, **more
    )
    check = mcu_disagreements if mcu else disagreements
    wrong = check(report["verify"]) if report.get("verify") else []
    for line in wrong:
        print(f"error: {line}", file=sys.stderr)
    status = EXIT_DISAGREES if wrong else 0
    if args.json:
        flat = {k: v for k, v in report.items() if k != "verify"}
        flat.update(report.get("verify", {}))
        if report.get("verify"):
            flat["agrees"] = not wrong
        print(json.dumps(flat))
        return status
    print(f"wrote the C controller (H = {report['horizon']}, preset {report['preset']!r}) to {report['out']}/")
    print(f"  build: make -C {report['out']}   (a C99 compiler and libm; DAQP {report['daqp_version']} inside)")
    absent = ", ".join(report.get("not_covered", []))
    print(f"  covers: {', '.join(report['covers'])}" + (f" (the pilot has no {absent})" if absent else ""))
    v = report.get("verify")
    if mcu:
        _print_mcu(report)
    elif v:
        print(
            f"  verify: {v['states']} recorded states ({', '.join(v['scenarios'])}), "
            f"largest command difference {v['max_abs_diff_rad_s']:.3g} rad/s ({v['max_rel_diff']:.2g} of the range), "
            f"{v['status_mismatches']} status mismatches, {v['qp_steps']} DAQP steps"
        )
        print(
            f"  step time: C median {v['c_median_us']:.1f} us, p99 {v['c_p99_us']:.1f} us; Python median "
            f"{v['python_median_us']:.1f} us, p99 {v['python_p99_us']:.1f} us (Python/C {v['python_over_c']:.1f}x); "
            f"{v['step_heap_allocations']} heap allocations in the C steps",
            file=sys.stdout,
        )
    return status


def _print_mcu(report: dict) -> None:
    """The cortex-m4f lines of the text report."""
    if not report.get("built"):
        print("  cortex-m4f: wrote Makefile.mcu and mcu/ (not built: no arm-none-eabi-gcc here)")
        return
    print(f"  cortex-m4f: {report['elf']}, flash {report['flash_bytes']} B, static RAM {report['static_ram_bytes']} B")
    v = report.get("verify")
    if v:
        print(
            f"  verify in QEMU: {v['states']} states, largest command difference {v['max_rel_diff']:.2g} of the range, "
            f"{v['status_mismatches']} status mismatches, {v['qp_steps']} DAQP steps; RAM {v['ram_bytes']} B "
            f"(static + heap + stack high-water); instructions per step median {v['step_instructions_median']:.0f}, "
            f"max {v['step_instructions_max']:.0f}"
        )
        for line in report.get("short_of_goals", []):
            print(f"  short of the goal: {line}")


def add_commands(subparsers) -> None:
    """Register ``dkmpc export``."""
    p = subparsers.add_parser("export", help="write DK-MPC as a self-contained C99 controller")
    p.add_argument("--model", required=True, help="model file")
    p.add_argument("--horizon", type=a.horizon, required=True, help="prediction horizon H [steps]")
    p.add_argument("--preset", choices=PRESETS, default="default", help="DK-MPC settings (default: the experiments')")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--verify", action="store_true", help="build it and replay recorded flights through C and Python")
    p.add_argument("--daqp-src", metavar="DIR", help="DAQP's unpacked source distribution (default: fetched, cached)")
    p.add_argument(
        "--target",
        choices=TARGETS,
        default="host",
        help="host: double precision, built and verified here; cortex-m4f: also the single-precision STM32F405 "
        "build (arm-none-eabi-gcc), verified in QEMU",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--force", action="store_true", help="replace an earlier export in --out")
    p.set_defaults(func=_export)
