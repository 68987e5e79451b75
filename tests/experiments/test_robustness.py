"""The robustness sweep: its jobs, its outputs, and the same results on every backend."""

import importlib.util
import json

import pytest

from dkmpc.errors import ConfigError
from dkmpc.experiments.conditions import parse_conditions
from dkmpc.experiments.robustness import RobustnessJob, build_jobs, fly_job, robustness, summarize
from dkmpc.experiments.runner import run_jobs
from dkmpc.experiments.setup import PlantSpec

HAVE_RAY = importlib.util.find_spec("ray") is not None
#: A tiny sweep on the true plant: 0.2 s flights.
TINY = [
    RobustnessJob("calm", "hover", "se3", None, 0, 0.2),
    RobustnessJob("noise+delay1", "steps", "se3", None, 0, 0.2),
    RobustnessJob("noise+delay1", "steps", "se3", None, 1, 0.2),
    RobustnessJob("gusts2+mass+20", "circle", "dkmpc", 3, 0, 0.2),
]


def _strip(rows):
    """The rows without the measured step times (wall clock, never the same twice)."""
    return [{k: v for k, v in r.items() if k != "step_time_us"} for r in rows]


def test_jobs_fly_random_conditions_once_per_seed_and_se3_once_per_horizon():
    jobs = build_jobs(parse_conditions("calm,noise"), ["hover"], ["dkmpc", "se3"], [10, 25], [0, 1, 2],
                      {"hover": 1.0}, PlantSpec())  # fmt: skip
    assert all(j.base == PlantSpec() and j.pilots.vehicle.name == "pelican" for j in jobs)
    keys = [(j.condition, j.controller, j.horizon, j.seed) for j in jobs]
    assert keys[:3] == [("calm", "dkmpc", 10, 0), ("calm", "dkmpc", 25, 0), ("calm", "se3", None, 0)]
    assert len([k for k in keys if k[0] == "noise"]) == 3 * 3
    assert len(set(keys)) == len(keys)


def test_a_job_is_a_pure_function_of_its_description():
    a, b = fly_job(TINY[1]), fly_job(TINY[1])
    assert _strip([a]) == _strip([b])
    c = fly_job(TINY[2])  # another seed: other noise
    assert c["rmse_position_m"] != a["rmse_position_m"]
    assert {"condition", "scenario", "controller", "horizon", "seed", "steady_offset_m", "crashed"} <= set(a)


def test_sweep_writes_report_and_summary(tmp_path):
    m = robustness(tmp_path, conditions=["calm", "noise"], scenarios=["hover"], controllers=["se3"], horizons=[3],
                   seeds=2, duration_s=0.2, workers=1)  # fmt: skip
    assert [(r["condition"], r["seed"]) for r in m["rows"]] == [("calm", 0), ("noise", 0), ("noise", 1)]
    assert [(e["condition"], e["runs"], e["crashes"]) for e in m["summary"]] == [("calm", 1, 0), ("noise", 2, 0)]
    assert json.loads((tmp_path / "metrics.json").read_text()) == m
    report = (tmp_path / "report.md").read_text()
    assert "| noise | se3 | – | 0/2 |" in report
    for f in m["figures"]:
        assert (tmp_path / f).stat().st_size > 10_000
    with pytest.raises(ConfigError, match="scenarios"):
        robustness(tmp_path, scenarios=["orbit"])
    with pytest.raises(ConfigError, match="controllers"):
        robustness(tmp_path, controllers=["lqr"], conditions=["calm"])


def test_summary_counts_crashes_apart():
    rows = [
        {"condition": "c", "scenario": "s", "controller": "x", "horizon": 5, "crashed": crashed, "crash_reason": why,
         "rmse_position_m": rmse, "steady_offset_m": rmse, "max_error_m": rmse, "step_time_us": 10.0}
        for crashed, why, rmse in ((False, None, 0.01), (True, "tilt", 3.0), (False, None, 0.03))
    ]  # fmt: skip
    (s,) = summarize(rows)
    assert (s["runs"], s["crashes"], s["crash_rate"]) == (3, 1, pytest.approx(1 / 3))
    assert s["rmse_position_m"] == {"median": 0.02, "min": 0.01, "max": 0.03}  # the crashed run left out
    assert s["crash_reasons"] == ["tilt"]
    steps = [dict(rows[0], settling_abs_max_s=v, overshoot_pct_max=1.0) for v in (0.0, 1.5, None)]
    (t,) = summarize(steps)
    assert t["settling_abs_max_s"] == {"median": 0.75, "min": 0.0, "max": 1.5} and t["unsettled"] == 1


@pytest.mark.slow
def test_same_results_on_local_processes():
    serial = run_jobs(fly_job, TINY, workers=1)
    pooled = run_jobs(fly_job, TINY, workers=2)
    assert _strip(serial) == _strip(pooled)


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_RAY, reason="Ray is not installed (pip install 'dkmpc[ray]')")
def test_same_results_on_ray():
    serial = run_jobs(fly_job, TINY, workers=1)
    on_ray = run_jobs(fly_job, TINY, backend="ray", workers=1)  # one worker: one import of dkmpc, on a 2-core CI
    assert _strip(serial) == _strip(on_ray)


def test_runner_refuses():
    with pytest.raises(ConfigError, match="backend"):
        run_jobs(fly_job, TINY, backend="dask")
    with pytest.raises(ConfigError, match="workers"):
        run_jobs(fly_job, TINY, workers=0)
    with pytest.raises(ConfigError, match="address"):
        run_jobs(fly_job, TINY, address="auto")
