"""docs/RESULTS.md is rendered from docs/results/*.json: the numbers of the files, each table dated with its CPU."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest

from dkmpc.errors import DkmpcError
from dkmpc.experiments.results_data import MAX_LIST, ResultsError, dumps, load_results, make_result, slim
from dkmpc.experiments.results_doc import main, render_folder, write_page
from dkmpc.machine import command_line, cpu_model, describe, machine_facts, vector_extensions

ROOT = Path(__file__).resolve().parents[1]
MACHINE = {
    "date": "2031-02-03T04:05:06Z",
    "cpu": "Test CPU 9000",
    "vector_extensions": ["avx2", "fma"],
    "cores": 4,
    "cores_usable": 4,
    "load_average": [1.5, 1.25, 1.0],
    "os": "Linux 6.0 x86_64",
    "python": "3.11.7",
    "numpy": "2.4.6",
    "torch": "2.13.0+cpu",
    "command": "dkmpc demo --out out/x --force",
}


def _run(rmse_m: float, median_us: float, crashed: bool = False, **extra) -> dict:
    return {
        "rmse_position_m": rmse_m,
        "r2_position": 0.9,
        "max_error_m": 2 * rmse_m,
        "step_time_us": {"median": median_us, "p99": 2 * median_us, "max": 3 * median_us},
        "crashed": crashed,
        "crash_reason": "tilt 81 deg beyond 80 deg" if crashed else None,
        "per_step_u": list(range(MAX_LIST + 10)),  # a per-step series: slimmed away
        **extra,
    }


def _demo() -> dict:
    stab = {"settling_time_s": {"band_abs_max": 0.98}, "overshoot_pct_max": 2.45}
    return {
        "machine": MACHINE,
        "config": {"flights": 4, "flight_s": 10.0, "presets": ["fast"], "shipped_model": False, "horizon": 10},
        "seed": 0,
        "timings_s": {"simulate": 1.0, "total": 12.3},
        "data": {"flights": 4, "samples": 4000, "minutes": 0.67},
        "evaluation": {
            "fast": {
                "horizons": [1, 10],
                "models": {
                    "deep_koopman": {"position_rmse_m": [0.00011, 0.00153], "attitude_rmse_rad": [0.0045, 0.0292]},
                    "dmdc": {"position_rmse_m": [0.00006, 0.00619], "attitude_rmse_rad": [0.0019, 0.0261]},
                },
                "eigenvalues": [[0.5, 0.1]] * 80,
                "windows": 100,
                "test_set": "held-out test flights [2]",
                "spectral_radius": 1.0,
            }
        },
        "tasks": {
            "stabilize": {
                "horizon": 10,
                "controllers": {
                    "dkmpc": _run(0.227781, 63.84, reference="steps", **stab),
                    "nmpc_fast": _run(0.215582, 953.2, reference="steps", **stab),
                },
            },
            "track": {"horizon": 10, "paths": {"circle": {"dkmpc": _run(0.0019, 68.9), "se3": _run(0.0244, 211.0)}}},
            "avoid": {
                "horizon": 10,
                "scenarios": {
                    "crossing": {
                        "dkmpc": _run(0.9496, 280.0, collisions=0, min_clearance_m=0.49, reached_goal=True),
                        "nmpc_ipopt": _run(
                            0.0082, 6221.0, True, collisions=0, min_clearance_m=0.98, reached_goal=False
                        ),
                    }
                },
            },
        },
    }


def _control_step() -> dict:
    rows = []
    for h in (5, 25):
        for c, med in (("dkmpc_c", 4.2), ("dkmpc", 37.7), ("nmpc_fast", 1315.0), ("nmpc_ipopt", 8010.0)):
            rows.append({"controller": c, "scenario": "circle", "horizon": h, "median_us": med * h / 25})
            rows[-1] |= {"p99_us": 2 * med, "max_us": 3 * med, "cpu_p99_us": 2 * med, "cpu_max_us": 3 * med}
    goals = [{"goal": "H=25 median <= 60 us", "met": True}, {"goal": "p99 <= 0.5 ms on every scenario", "met": False}]
    machine = MACHINE | {
        "cpu": "Other CPU 42",
        "vector_extensions": ["avx512f", "avx2"],
        "date": "2031-02-04T00:00:00Z",
    }
    return {"machine": machine, "cflags": "-O3 -march=native", "model": "m.safetensors", "steps": 600} | {
        "results": rows,
        "goals": goals,
    }


def _write(folder: Path, produced: dict | None = None, control: dict | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    produced = produced or _demo()
    (folder / "demo.json").write_text(dumps(make_result("demo", produced, "dkmpc demo --out out/x --force", wall_s=99)))
    control = control or _control_step()
    cs = make_result("control_step", control, "python benchmarks/control_step.py --json", wall_s=120)
    (folder / "control_step.json").write_text(dumps(cs))
    return folder


def test_the_numbers_of_the_json_are_in_the_tables(tmp_path):
    page = render_folder(_write(tmp_path / "r"))
    for text in ("22.78", "**21.56**", "63.8", "953", "0.98", "2.5", "0.19", "**0.19**", "2.44", "0.49"):
        assert text in page, text
    assert "6221 (crashed)" in page and "yes (tilt 81 deg beyond 80 deg)" in page
    assert "0.98 (crashed)" in page and "**0.49**" not in page  # a crashed run is not ranked: nothing to beat
    assert "| 25 | **4.2 / 8.4 / 12.6** |" in page  # the C step, best of its row
    assert "313x" in page  # nmpc_fast / dkmpc_c at H = 25
    assert "p99 <= 0.5 ms on every scenario: **NOT met**" in page
    # open loop: position [mm], attitude [mrad]; DMDc ahead at one step, named as the best
    assert "| position [mm] | 1 | 0.11 | **0.06** | `dmdc` |" in page
    assert "per_step_u" not in (tmp_path / "r" / "demo.json").read_text()


def test_a_baseline_ahead_is_shown_and_listed(tmp_path):
    page = render_folder(_write(tmp_path / "r"))
    row = next(line for line in page.splitlines() if line.startswith("| raw steps | RMSE [cm]"))
    assert row.endswith("| `nmpc_fast` |") and "**21.56**" in row and "**22.78**" not in row
    short = page.split("## What falls short", 1)[1]
    assert "`nmpc_fast` 21.56 against `dkmpc` 22.78" in short
    assert "goal not met: p99 <= 0.5 ms on every scenario" in short
    assert "`dmdc` 0.06 against `deep_koopman` 0.11" in short


def test_every_table_is_headed_with_its_date_cpu_load_and_command(tmp_path):
    page = render_folder(_write(tmp_path / "r"))
    head, tables = None, 0
    for line in page.splitlines():
        if line.startswith("## "):
            head = None
        elif line.startswith("> Measured "):
            head = line
        elif line.startswith("|---"):
            assert head is not None, "a table without its machine above it"
            assert ("2031-02-03T04:05:06Z" in head and "Test CPU 9000 (AVX2)" in head) or (
                "2031-02-04T00:00:00Z" in head and "Other CPU 42 (AVX-512)" in head
            )
            assert "4 cores" in head and "load 1.50 / 1.25 / 1.00" in head
            tables += 1
    assert tables >= 5
    assert "> Reproduce, 99 s: `dkmpc demo --out out/x --force`" in page
    assert "> Reproduce, 120 s: `python benchmarks/control_step.py --json`" in page
    assert "previous stop" not in page.lower() and "this stop" not in page.lower()


def test_a_changed_number_changes_the_page(tmp_path):
    before = render_folder(_write(tmp_path / "a"))
    changed = copy.deepcopy(_demo())
    changed["tasks"]["stabilize"]["controllers"]["dkmpc"]["rmse_position_m"] = 0.2001
    after = render_folder(_write(tmp_path / "b", changed))
    assert before != after
    assert "22.78" in before and "22.78" not in after and "**20.01**" in after
    # now DK-MPC is ahead on that row: it is no longer listed as falling short
    assert "`nmpc_fast` 21.56 against" not in after.split("## What falls short", 1)[1]


def test_the_render_is_deterministic_and_sorted(tmp_path):
    a, b = _write(tmp_path / "a"), tmp_path / "b"
    b.mkdir()
    for name in ("control_step.json", "demo.json"):  # another creation order
        (b / name).write_text((a / name).read_text())
    assert render_folder(a) == render_folder(b) == render_folder(a)
    page = render_folder(a)
    assert page.index("## Headline: dkmpc demo") < page.index("## Time per control step")


@pytest.mark.parametrize(
    "text, expect",
    [
        ('{"format": "dkmpc-results", "version": 1, ', "not JSON"),
        ("[1, 2]", "not a dkmpc result file"),
        ('{"format": "dkmpc-results", "version": 1, "kind": "nope"}', "unknown kind"),
        ('{"format": "dkmpc-results", "version": 1, "kind": "demo", "command": "x", "results": {}}', "machine"),
    ],
)
def test_a_malformed_file_is_one_line_error(tmp_path, capsys, text, expect):
    folder = _write(tmp_path / "r")
    (folder / "bad.json").write_text(text)
    with pytest.raises(DkmpcError, match=expect) as info:
        render_folder(folder)
    assert "bad.json" in str(info.value) and "\n" not in str(info.value)
    assert main([str(folder), str(tmp_path / "out.md")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err
    assert not (tmp_path / "out.md").exists()


def test_a_file_missing_what_its_kind_needs_is_one_line_error(tmp_path):
    folder = _write(tmp_path / "r")
    data = json.loads((folder / "control_step.json").read_text())
    del data["results"]["results"]
    (folder / "control_step.json").write_text(json.dumps(data))
    with pytest.raises(ResultsError, match=r"control_step\.json: the control_step results .*'results'"):
        render_folder(folder)
    with pytest.raises(ResultsError, match="no such folder"):
        load_results(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsError, match="no result file"):
        load_results(tmp_path / "empty")


def test_the_page_is_written_atomically(tmp_path):
    folder = _write(tmp_path / "r")
    out = tmp_path / "docs" / "RESULTS.md"
    assert write_page(folder, out) == out
    assert out.read_text() == render_folder(folder)
    assert sorted(p.name for p in out.parent.iterdir()) == ["RESULTS.md"]


def test_the_module_runs_as_a_command(tmp_path):
    folder = _write(tmp_path / "r")
    out = tmp_path / "page.md"
    run = subprocess.run(
        [sys.executable, "-m", "dkmpc.experiments.results_doc", str(folder), str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert out.read_text() == render_folder(folder)


def test_the_committed_page_is_the_render_of_the_committed_results():
    committed = (ROOT / "docs" / "RESULTS.md").read_text()
    assert committed == render_folder(ROOT / "docs" / "results"), (
        "docs/RESULTS.md differs from the render of docs/results/: run `make results` (never edit the page by hand)"
    )


def test_the_committed_results_name_their_machine_and_stay_small():
    files = sorted((ROOT / "docs" / "results").glob("*.json"))
    assert files and sum(f.stat().st_size for f in files) < 400_000
    for r in load_results(ROOT / "docs" / "results"):
        m = r.machine
        assert m["date"][:2] == "20" and m["cpu"] and m["cores"] >= 1 and r.data["command"]
        assert "load_average" in m and "python" in m


def test_slim_drops_series_and_rounds():
    out = slim({"a": 0.123456789, "figures": ["x.png"], "u": list(range(100)), "rows": [{"b": 1 / 3}] * 100})
    assert out == {"a": 0.123457, "rows": [{"b": 0.333333}] * 100}


CPUINFO_X86 = "processor\t: 0\nmodel name\t: Some x86 CPU\nflags\t\t: fpu sse2 avx avx2 fma avx512f avx512bw\n"
CPUINFO_ARM = "processor\t: 0\nBogoMIPS\t: 50.00\nFeatures\t: fp asimd evtstrm sve\nCPU implementer\t: 0x41\n"


def test_machine_facts_from_a_cpuinfo(tmp_path):
    x86, arm = tmp_path / "x86", tmp_path / "arm"
    x86.write_text(CPUINFO_X86)
    arm.write_text(CPUINFO_ARM)
    assert cpu_model(str(x86)) == "Some x86 CPU"
    assert vector_extensions(str(x86)) == ["avx512f", "avx512bw", "avx2", "fma"]
    assert vector_extensions(str(arm)) == ["sve", "asimd"]
    assert cpu_model(str(arm))  # no model name: what platform knows, never empty
    assert "(AVX-512)" in describe({"cpu": "c", "vector_extensions": ["avx512f", "avx2"], "date": "d"})
    assert "(NEON)" in describe({"cpu": "c", "vector_extensions": ["asimd"], "date": "d"})


def test_machine_facts_of_this_machine():
    f = machine_facts(["benchmarks/control_step.py", "--json", "a b"])
    assert set(f) >= {"date", "cpu", "vector_extensions", "cores", "load_average", "python", "numpy", "command"}
    assert f["date"].endswith("Z") and isinstance(f["vector_extensions"], list)
    assert f["command"] == "python benchmarks/control_step.py --json 'a b'"
    assert command_line(["/x/.venv/bin/dkmpc", "demo", "--out", "d"]) == "dkmpc demo --out d"
