"""``dkmpc ablation``: the ladder runs from ``paper`` exactly to ``default`` exactly, one change at a time."""

import json

import pytest

from dkmpc.errors import ConfigError
from dkmpc.experiments.ablation import LADDER, STEP_KEYS, AblationPlan, ablation, ladder, ladder_configs
from dkmpc.koopman.config import preset


def _fields(cfg):
    return {(sec, k): v for sec, d in cfg.to_dict().items() for k, v in d.items()}


def test_the_ladder_starts_at_paper_ends_at_default_and_every_step_changes_only_its_fields():
    configs = list(ladder().values())
    assert configs[0] == preset("paper") and configs[-1] == preset("default")
    assert configs[1] != preset("paper")  # negative control: the comparison can fail
    for before, after, step in zip(configs, configs[1:], LADDER[1:]):
        changed = {k for (_, k), v in _fields(after).items() if _fields(before)[_, k] != v}
        assert changed and changed <= {k for k, _ in step.settings}, step.key


def test_every_step_trains_with_the_common_settings_and_the_overrides():
    for cfg in ladder_configs((("epochs", 2),)).values():
        assert cfg.train.epochs == 2 and cfg.train.test_fraction == 0.0


def test_plan_refusals():
    with pytest.raises(ConfigError, match="steps"):
        AblationPlan(steps=("paper", "dropout"))
    with pytest.raises(ConfigError, match="path"):
        AblationPlan(path="square")
    with pytest.raises(ConfigError, match="flights"):
        AblationPlan(flights=2)
    with pytest.raises(ConfigError, match="epochs"):
        AblationPlan(overrides=(("epochs", 0),))


def test_the_experiment_trains_judges_and_flies_each_step(tmp_path):
    from dkmpc.cli.ablation import ABLATION_PATTERNS
    from dkmpc.cli.outputs import claim_output
    from dkmpc.fileio import close_run_folders

    plan = AblationPlan(
        flights=3,
        test_flights=1,
        flight_s=6.0,
        steps=("paper", "heading"),
        horizons=(5,),
        run_s=3.0,
        overrides=(("epochs", 1),),
    )
    claim_output(tmp_path / "out", folder_patterns=ABLATION_PATTERNS)
    try:
        m = ablation(tmp_path / "out", plan, workers=1)
    finally:
        close_run_folders()
    out = tmp_path / "out"
    assert [s["step"] for s in m["steps"]] == ["paper", "heading"]
    paper, default = m["steps"]
    # the paper's MLP decoder cannot give the state back; a lift that contains the state gives it exactly
    assert paper["autoencoder_floor_m"] > 0.05 and default["autoencoder_floor_m"] < 1e-4
    # the floor bounds the one-step error from below on the paper's model; default predicts far better
    assert paper["position_rmse_m"][0] >= 0.5 * paper["autoencoder_floor_m"]
    assert default["position_rmse_m"][1] < 0.2 * paper["position_rmse_m"][1]
    assert {"dmdc", "edmd", "nominal"} <= set(m["baselines"])
    assert {(f["step"], f["horizon"]) for f in m["flights"]} == {("paper", 5), ("heading", 5)}
    flown = {f["step"]: f for f in m["flights"]}
    assert not flown["heading"]["crashed"] and flown["heading"]["rmse_position_m"] < 0.1
    report = (out / "report.md").read_text()
    assert report.count("| `") == 2 and "{'epochs': 1}" in report
    assert (out / "ablation.png").is_file() and len(list((out / "models").glob("*.safetensors"))) == 2
    listed = json.loads((out / ".dkmpc-manifest.json").read_text())["files"]
    assert {"data/train.npz", "data/test.npz", "models/paper.safetensors", "report.md"} <= set(listed)
    assert json.loads((out / "metrics.json").read_text())["plan"]["steps"] == ["paper", "heading"]


def test_the_command_refuses_an_unknown_step_before_writing(tmp_path, capsys):
    from dkmpc.cli import main

    assert main(["ablation", "--steps", "paper,nope", "--out", str(tmp_path / "o")]) == 2
    assert main(["ablation", "--set", "epochs=0", "--out", str(tmp_path / "o")]) == 2
    assert "--set: epochs is 0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert STEP_KEYS[0] == "paper"
