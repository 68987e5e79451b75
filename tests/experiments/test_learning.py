"""``dkmpc learning`` end to end at a tiny size: drawn vehicles, their data, both learners, every controller."""

import json

import numpy as np
import pytest

from dkmpc.errors import ConfigError
from dkmpc.experiments.learning import LearningPlan, VehicleRanges, draw_worlds, learning, peak_to_mean, true_vehicle
from dkmpc.plant.profiles import PELICAN


def test_vehicles_are_drawn_within_the_ranges_seeded_and_unlike_the_profile():
    ranges = VehicleRanges()
    worlds = draw_worlds(PELICAN, [0, 1, 2], ranges)
    assert draw_worlds(PELICAN, [1], ranges) == [worlds[1]]  # a seed draws the same vehicle alone
    for w in worlds:
        for name in ("mass_scale", "thrust_scale", "motor_tau_scale", "drag_scale", "inertia_scale"):
            lo, hi = getattr(ranges, name)
            assert lo <= getattr(w, name) <= hi
        assert true_vehicle(w, 0).thrust_to_weight >= 1.15
    assert len({w.mass_scale for w in worlds}) == 3
    assert true_vehicle(worlds[0], 0).name == "pelican-drawn-0"
    with pytest.raises(ConfigError, match="low <= high"):
        VehicleRanges(mass_scale=(1.2, 1.1))


def test_a_peak_speed_is_the_paths_largest_speed():
    from dkmpc.experiments.learning import PATH_SIZES_M
    from dkmpc.experiments.track import build_path

    for path in PATH_SIZES_M:
        ref = build_path(path, 12.0, 0.01, 2.0 * peak_to_mean(path, 0.01), PATH_SIZES_M[path])
        assert ref.demand()["peak_speed_m_s"] == pytest.approx(2.0, rel=1e-4)  # sampled at dt


def test_plan_refusals():
    with pytest.raises(ConfigError, match="paths"):
        LearningPlan(paths=("square",))
    with pytest.raises(ConfigError, match="minutes"):
        LearningPlan(minutes=(0.0,))
    with pytest.raises(ConfigError, match="cannot read"):
        LearningPlan(conditions=("windy",))


def test_the_experiment_flies_every_controller_on_each_drawn_vehicle(tmp_path):
    plan = LearningPlan(
        seeds=(4,),
        minutes=(0.5,),
        speeds_m_s=(1.0,),
        paths=("circle",),
        conditions=("calm",),
        horizons=(5,),
        dkmpc_settings=(("epochs", 1),),
        residual_settings=(("epochs", 3), ("hidden", (8,))),
        flight_s=10.0,
        run_s=3.0,
    )
    from dkmpc.cli.learning import LEARNING_PATTERNS
    from dkmpc.cli.outputs import claim_output
    from dkmpc.fileio import close_run_folders

    claim_output(tmp_path / "out", folder_patterns=LEARNING_PATTERNS)
    try:
        m = learning(tmp_path / "out", plan, workers=1)
    finally:
        close_run_folders()
    # the data and models the workers wrote are the run's: a rerun with --force may replace them
    listed = json.loads((tmp_path / "out" / ".dkmpc-manifest.json").read_text())["files"]
    assert {"data/vehicle-4.npz", "plan.json", "metrics.json"} <= set(listed)
    assert sum(f.startswith("models/") for f in listed) == 2
    claim_output(tmp_path / "out", force=True, folder_patterns=LEARNING_PATTERNS)
    close_run_folders()
    rows = {r["controller"]: r for r in m["rows"]}
    assert set(rows) == {"dkmpc", "nmpc_residual", "nmpc_fast", "nmpc_oracle"}
    assert rows["dkmpc"]["minutes"] == 0.5 and rows["nmpc_fast"]["minutes"] is None
    # one envelope for all: the tighter of the drawn vehicle's and the profile's
    tilts = {r["tilt_limit_rad"] for r in m["rows"]}
    assert len(tilts) == 1 and 0.2 < tilts.pop() < 1.0
    # NMPC told the true vehicle beats NMPC told the profile on it (the drawn vehicle is far from the profile)
    assert not rows["nmpc_oracle"]["crashed"]
    assert rows["nmpc_oracle"]["rmse_position_m"] < rows["nmpc_fast"]["rmse_position_m"]
    out = tmp_path / "out"
    assert json.loads((out / "metrics.json").read_text())["plan"]["minutes"] == [0.5]
    assert (out / "report.md").read_text().count("| 1 |") == 1
    assert (out / "learning_sample_efficiency.png").is_file() and (out / "learning_rmse_dkmpc.png").is_file()
    assert len(list((out / "models").glob("*.safetensors"))) == 2 and (out / "data" / "vehicle-4.npz").is_file()
    assert [t["kind"] for t in m["training"]] == ["dkmpc", "nmpc_residual"]
    assert np.isfinite(m["training"][1]["val_rmse_with_residual_m_s2"])


def test_results_page_renders_the_experiment_from_its_json(tmp_path):
    from pathlib import Path

    from dkmpc.experiments.results_cells import Shortfalls
    from dkmpc.experiments.results_data import Result, make_result
    from dkmpc.experiments.results_tasks import learning as render

    summary = []
    for name, minutes, rmse in (("dkmpc", 5.0, 0.4), ("nmpc_residual", 5.0, 0.9), ("nmpc_fast", None, 1.7),
                                ("nmpc_oracle", None, 0.2)):  # fmt: skip
        summary.append({"controller": name, "minutes": minutes, "path": "circle", "peak_speed_m_s": 2.0,
                        "condition": "calm", "horizon": 10, "runs": 2, "crashes": 0,
                        "rmse_cm": {"median": rmse, "min": rmse, "max": rmse}})  # fmt: skip
    plan = {"profile": "pelican", "ranges": {"mass_scale": [0.8, 1.3]}, "minutes": [5.0], "paths": ["circle"],
            "conditions": ["calm"], "horizons": [10], "speeds_m_s": [2.0], "flight_s": 40.0, "run_s": 12.0}  # fmt: skip
    produced = {"machine": {"cpu": "test CPU"}, "plan": plan, "summary": summary,
                "vehicles": [{"seed": 0, "scales": {"mass_scale": 1.1}, "thrust_to_weight": 1.6}]}  # fmt: skip
    r = Result(Path("learning.json"), make_result("learning", produced, "dkmpc learning --out X"))
    sf = Shortfalls()
    text = "\n".join(render(r, sf))
    assert "| 2 | 0.20 | **0.40** | 0.90 | 1.70 | `dkmpc, 5 min` |" in text  # the oracle beside, unranked
    assert "mass 0.8-1.3x" in text and "| 0 | 1.10 | 1.60 |" in text
    assert not sf.items  # DK-MPC ahead: no shortfall
    # the negative control: nominal NMPC ahead is said in the shortfalls
    summary[2]["rmse_cm"]["median"] = 0.3
    sf = Shortfalls()
    r = Result(Path("learning.json"), make_result("learning", produced, "dkmpc learning --out X"))
    assert "**0.30** | `nmpc_fast` |" in "\n".join(render(r, sf)) and len(sf.items) == 1
