"""CLI: train --show-config, train, model info --json, evaluate --json, errors exit 2."""

import json

import pytest

from dkmpc.cli import main
from dkmpc.data.flight import Flight, FlightSet
from dkmpc.koopman.config import preset

#: One epoch of a tiny model.
FAST_TINY = ["--set", "epochs=1", "--set", "hidden=8", "--set", "latent_dim=31"]


def test_show_config_prints_resolved_config(capsys):
    assert main(["train", "--preset", "paper", "--show-config"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == preset("paper").to_dict()
    assert main(["train", "--preset", "fast", "--set", "epochs=7", "--set", "hidden=32,16", "--show-config"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["train"]["epochs"] == 7 and out["model"]["hidden"] == [32, 16]
    assert out["model"]["latent_dim"] == preset("fast").model.latent_dim and out["train"]["optimizer"] == "adam"
    assert out != preset("fast").to_dict()  # negative control: the settings changed the config


def test_a_toml_config_then_set_then_flags(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[train]\nepochs = 3\nlr = 0.002\n\n[model]\nhidden = [16, 16]\n")
    argv = ["train", "--preset", "fast", "--config", str(cfg), "--set", "lr=0.005", "--seed", "9", "--show-config"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["train"]["epochs"], out["train"]["lr"], out["train"]["seed"]) == (3, 0.005, 9)
    assert out["model"]["hidden"] == [16, 16]
    assert main(["train", "--set", "seed=1", "--seed", "2", "--show-config"]) == 2
    assert "give one" in capsys.readouterr().err
    assert main(["train", "--set", "lr=1", "--set", "lr=2", "--show-config"]) == 2
    assert "given twice" in capsys.readouterr().err
    cfg.write_text("[train\nepochs = 3\n")
    assert main(["train", "--config", str(cfg), "--show-config"]) == 2
    assert "not a readable TOML config" in capsys.readouterr().err


def test_split_flags_set_the_split_fields(capsys):
    argv = ["train", "--preset", "default", "--split", "speed", "--set", "test_fraction=0.3", "--show-config"]
    assert main(argv) == 0
    train = json.loads(capsys.readouterr().out)["train"]
    assert (train["split_rule"], train["test_fraction"]) == ("speed", 0.3)
    assert train["val_fraction"] == preset("default").train.val_fraction
    assert main(["train", "--split", "fastest", "--show-config"]) == 2
    assert "--split" in capsys.readouterr().err


def test_config_file_with_unknown_key_exits_2(tmp_path, capsys):
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"epochs": 3, "dropout": 0.5}))
    assert main(["train", "--preset", "fast", "--config", str(cfg), "--show-config"]) == 2
    assert "dropout" in capsys.readouterr().err


@pytest.fixture(scope="module")
def cli_fs(lin_fs):
    """The linear test flights with states scaled by 0.1: the CLI loads data through the plausibility checks,
    which refuse the unscaled set's pitch of 6.8 rad (a ZYX pitch lies within +-pi/2)."""
    return FlightSet([Flight(f.t_s, 0.1 * f.x, f.u, f.rotor_speeds, dict(f.meta)) for f in lin_fs], dict(lin_fs.meta))


@pytest.fixture(scope="module")
def trained(cli_fs, tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    data = d / "lin.npz"
    cli_fs.save(data)
    model = d / "m.dkm"
    rc = main(
        [
            "train",
            "--data",
            str(data),
            "--preset",
            "fast",
            "--set",
            "epochs=1",
            "--set",
            "hidden=8",
            "--set",
            "latent_dim=31",
            "--set",
            "polish_iters=3",
            "--out",
            str(model),
            "--vehicle",
            "pelican",
            "--no-progress",
        ]
    )
    assert rc == 0
    return data, model


def test_model_info_json(trained, cli_fs, capsys):
    _, model = trained
    capsys.readouterr()
    assert main(["model", "info", str(model), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["latent_dim"] == 31 and info["state_dim"] == 16
    assert info["config"]["model"]["thrust_features"] and info["config"]["model"]["kinematic_rows"]
    assert info["config"]["train"]["epochs"] == 1 and info["vehicle"]["name"] == "pelican"
    assert info["vehicle"]["motor_tau_s"] == 0.02 and len(info["vehicle"]["hover_input_rad_s"]) == 4
    assert info["meta"]["polish"]["iters"] == 3 and isinstance(info["meta"]["polish"]["kept"], bool)
    assert info["meta"]["data_fingerprint"] == cli_fs.fingerprint() and info["meta"]["preset"] == "fast"
    assert info["config"]["model"]["hidden"] == [8] and info["spectral_radius"] > 0


def test_evaluate_json_shape(trained, tmp_path, capsys):
    data, model = trained
    capsys.readouterr()
    out = tmp_path / "eval"
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(model),
                "--data",
                str(data),
                "--out",
                str(out),
                "--horizons",
                "1,10,50",
                "--stride",
                "20",
                "--json",
            ]
        )
        == 0
    )
    m = json.loads(capsys.readouterr().out)
    assert m["horizons"] == [1, 10, 50]
    for name in ("deep_koopman", "dmdc", "edmd", "nominal"):
        entry = m["models"][name]
        assert len(entry["position_rmse_m"]) == 3 and len(entry["attitude_rmse_rad"]) == 3
        assert set(entry["r2"]) >= {"px", "py", "pz", "roll", "pitch", "yaw"}
    assert isinstance(m["spectral_radius"], float)
    assert json.loads((out / "metrics.json").read_text())["horizons"] == [1, 10, 50]
    for fig in ("error_vs_horizon.png", "loss_convergence.png", "prediction.png", "prediction_fan.png"):
        assert (out / fig).stat().st_size > 1000


def test_broken_model_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.dkm"
    bad.write_bytes(b"not a model")
    assert main(["model", "info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dkmpc: error:") and "Traceback" not in err


def _faster(fs, factor):
    """The flights with every velocity and body rate times ``factor`` (positions and angles kept)."""
    out = []
    for f in fs:
        x = f.x.copy()
        x[:, 6:12] *= factor
        out.append(Flight(f.t_s, x, f.u, f.rotor_speeds, dict(f.meta)))
    return FlightSet(out, dict(fs.meta))


def test_evaluate_other_data_fits_baselines_on_the_models_training_flights(trained, cli_fs, tmp_path, capsys):
    _, model = trained
    other = tmp_path / "other.npz"
    _faster(cli_fs, 1.0).subset([0, 1]).save(other)  # inside the training range
    out = tmp_path / "e1"
    capsys.readouterr()
    assert main(["evaluate", "--model", str(model), "--data", str(other), "--out", str(out), "--json"]) == 0
    cap = capsys.readouterr()
    m = json.loads(cap.out)
    assert {"deep_koopman", "dmdc", "edmd", "nominal"} <= set(m["models"])
    info = json.loads(main_info(model, capsys))
    assert m["baseline_set"].startswith(f"the model's training flights {info['meta']['split']['train']}")
    assert m["test_flights"] == 2 and m["warnings"] == [] and "warning" not in cap.err
    # the same file seen faster than it was trained: one warning line on stderr, and in metrics.json
    fast = tmp_path / "fast.npz"
    _faster(cli_fs, 3.0).subset([0, 1]).save(fast)
    assert main(["evaluate", "--model", str(model), "--data", str(fast), "--out", str(tmp_path / "e2"), "--json"]) == 0
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.startswith("warning:")]
    assert len(lines) == 1 and "leave the model's training range" in lines[0] and "speed" in lines[0]
    saved = json.loads((tmp_path / "e2" / "metrics.json").read_text())
    assert saved["warnings"] == [lines[0].removeprefix("warning: ")]
    speed = next(e for e in saved["range_excess"] if e["channel"] == "speed")
    trained_max = info["meta"]["training_range"]["speed"][1]
    assert speed["trained"][1] == trained_max and speed["data"][1] > trained_max
    assert speed["beyond"] == pytest.approx(speed["data"][1] - trained_max) and 0 < speed["samples_outside"] <= 1
    assert not any(e["channel"].startswith("rotor") for e in saved["range_excess"])  # rotors were not changed


def main_info(model, capsys):
    assert main(["model", "info", str(model), "--json"]) == 0
    return capsys.readouterr().out


def test_evaluate_other_data_without_the_training_file_refuses(cli_fs, tmp_path, capsys):
    data = tmp_path / "lin.npz"
    cli_fs.save(data)
    model = tmp_path / "m.dkm"
    args = ["train", "--data", str(data), "--preset", "fast", *FAST_TINY]
    assert main([*args, "--out", str(model), "--vehicle", "pelican", "--no-progress"]) == 0
    other = tmp_path / "other.npz"
    cli_fs.subset([0]).save(other)
    kept = tmp_path / "kept.npz"
    data.rename(kept)
    capsys.readouterr()
    assert main(["evaluate", "--model", str(model), "--data", str(other), "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "give --baseline-data FILE" in err
    # with --baseline-data the model's training file: its training split again
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(model),
                "--data",
                str(other),
                "--baseline-data",
                str(kept),
                "--out",
                str(tmp_path / "e"),
                "--json",
            ]
        )
        == 0
    )
    m = json.loads(capsys.readouterr().out)
    assert m["baseline_set"].startswith("the model's training flights") and "dmdc" in m["models"]
    # a changed training file is not the model's: its fingerprint differs
    cli_fs.subset([1, 2, 3]).save(data)
    assert main(["evaluate", "--model", str(model), "--data", str(other), "--out", str(tmp_path / "e3")]) == 2
    assert "give --baseline-data" in capsys.readouterr().err


def test_a_time_split_trains_on_the_start_of_one_long_flight_and_evaluate_scores_its_end(cli_fs, tmp_path, capsys):
    longest = max(cli_fs.flights, key=len)
    one = FlightSet([longest], dict(cli_fs.meta))
    data = tmp_path / "one.npz"
    one.save(data)
    model = tmp_path / "m.dkm"
    argv = ["train", "--data", str(data), "--preset", "fast", *FAST_TINY]
    assert main([*argv, "--split", "time", "--out", str(model), "--vehicle", "pelican", "--no-progress"]) == 0
    out = tmp_path / "eval"
    capsys.readouterr()
    argv = ["evaluate", "--model", str(model), "--data", str(data), "--out", str(out), "--horizons", "1,10"]
    assert main([*argv, "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    n = len(longest)
    assert "held-out last blocks in time" in m["test_set"] and m["test_set"].endswith("(1)")
    assert m["test_set"] and m["models"]["deep_koopman"]["position_rmse_m"]
    from dkmpc.koopman.io import model_info

    blocks = model_info(model)["meta"]["split_blocks"]
    assert blocks["test"] == [[0, n - round(0.15 * n), n]] and blocks["train"][0][2] < blocks["val"][0][2]
