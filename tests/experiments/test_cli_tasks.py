"""The experiment CLI on the true plant, with the SE3 controller (fast, no model needed)."""

import json
from pathlib import Path

import pytest

from dkmpc.cli import main

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
REQUIRED = {
    "controller",
    "horizon",
    "r2_position",
    "r2",
    "rmse_position_m",
    "max_error_m",
    "step_time_us",
    "solver_failures",
    "crashed",
}


def test_track_csv_reference_json(tmp_path, capsys):
    rc = main(
        [
            "track",
            "--reference",
            str(FIXTURES / "reference_line.csv"),
            "--controller",
            "se3",
            "--out",
            str(tmp_path / "trk"),
            "--json",
        ]
    )
    assert rc == 0
    metrics = json.loads(capsys.readouterr().out)
    assert set(metrics) >= REQUIRED
    assert metrics["controller"] == "se3" and metrics["crashed"] is False
    # a 0.5 m slow move flown by SE3 stays within a few cm of the reference
    assert metrics["max_error_m"] < 0.1
    assert set(metrics["step_time_us"]) == {"median", "p99", "max"}
    assert (tmp_path / "trk" / "metrics.json").is_file()
    assert list((tmp_path / "trk").glob("*.png"))


def test_bad_controller_list_exits_2(tmp_path, capsys):
    rc = main(["stabilize", "--controllers", "dkmpc,lqr", "--out", str(tmp_path / "x")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "argument --controllers" in err and "unknown lqr" in err and len(err.strip().splitlines()) == 1
    assert main(["stabilize", "--controllers", "", "--out", str(tmp_path / "x")]) == 2
    assert "argument --controllers" in capsys.readouterr().err
    both = ["track", "--controllers", "se3", "--controller", "se3", "--out", str(tmp_path / "x")]
    assert main(both) == 2
    assert "not allowed with" in capsys.readouterr().err


def test_missing_model_file_exits_2(tmp_path, capsys):
    rc = main(
        ["track", "--model", str(tmp_path / "nope.safetensors"), "--controllers", "dkmpc", "--out", str(tmp_path / "x")]
    )
    assert rc == 2
    assert "nope.safetensors" in capsys.readouterr().err


def test_bad_wind_exits_2(tmp_path, capsys):
    rc = main(["track", "--controllers", "se3", "--wind-m-s", "1,2", "--out", str(tmp_path / "x")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "argument --wind-m-s" in err and "expected 3" in err


@pytest.mark.parametrize(
    "cmd", ["stabilize", "track", "moving-target", "avoid", "sweep", "robustness", "demo", "reproduce"]
)
def test_every_task_has_help(cmd, capsys):
    assert main([cmd, "--help"]) == 0
    assert "--out" in capsys.readouterr().out


def test_stabilize_duration_is_split_over_the_set_points(tmp_path, capsys):
    from dkmpc.experiments.stabilize import DEFAULT_TARGETS

    rc = main(["stabilize", "--controllers", "se3", "--duration-s", "2", "--out", str(tmp_path / "st"), "--json"])
    assert rc == 0
    m = json.loads(capsys.readouterr().out)
    assert m["hold_s"] == 2 / len(DEFAULT_TARGETS)
    assert abs(m["controllers"]["se3"]["duration_s"] - 2.0) < 0.011


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--mass-scale", "0"], "argument --mass-scale"),
        (["--inertia-scale", "x"], "argument --inertia-scale"),
        (["--gusts", "-1"], "argument --gusts"),
        (["--sensor-noise", "loud"], "argument --sensor-noise"),
        (["--sensor-noise", "0.01,0.5"], "argument --sensor-noise"),
        (["--delay-steps", "-1"], "argument --delay-steps"),
        (["--meas-delay-steps", "1.5"], "argument --meas-delay-steps"),
        (["--thrust-scale", "0.5"], "--thrust-scale"),  # a plant that cannot hover
        (["--speed-m-s", "0"], "argument --speed-m-s"),
        (["--path", "square"], "argument --path"),
    ],
)
def test_world_flags_are_checked(tmp_path, capsys, flags, named):
    rc = main(["track", "--controllers", "se3", *flags, "--out", str(tmp_path / "x")])
    assert rc == 2
    err = capsys.readouterr().err
    assert named in err and len(err.strip().splitlines()) == 1


def test_track_flies_a_built_in_path_at_a_speed_in_a_world(tmp_path, capsys):
    rc = main(
        ["track", "--controller", "se3", "--path", "circle", "--speed-m-s", "1.5", "--radius-m", "0.8",
         "--duration-s", "1", "--wind-m-s", "2,0,0", "--mass-scale", "1.1", "--sensor-noise", "nominal",
         "--delay-steps", "1", "--meas-delay-steps", "1", "--seed", "3", "--out", str(tmp_path / "t"), "--json"]
    )  # fmt: skip
    assert rc == 0
    m = json.loads(capsys.readouterr().out)
    assert m["controller"] == "se3" and not m["crashed"] and m["duration_s"] == pytest.approx(1.0)
    assert m["steady_offset_m"] >= 0 and len(m["steady_offset_xyz_m"]) == 3
    both = ["track", "--reference", str(FIXTURES / "reference_line.csv"), "--path", "circle", "--out", str(tmp_path)]
    assert main(both) == 2
    assert "--reference" in capsys.readouterr().err


def test_stabilize_in_a_world(tmp_path, capsys):
    rc = main(["stabilize", "--controllers", "se3", "--duration-s", "1", "--gusts", "1", "--wind-m-s", "3,0,0",
               "--delay-steps", "2", "--out", str(tmp_path / "s"), "--json"])  # fmt: skip
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["controllers"]["se3"]["crashed"] is False


def test_robustness_command(tmp_path, capsys):
    out = tmp_path / "rb"
    rc = main(["robustness", "--conditions", "calm,wind3+mass+20", "--scenarios", "hover", "--controllers", "se3",
               "--seeds", "2", "--duration-s", "0.3", "--workers", "1", "--out", str(out), "--json"])  # fmt: skip
    assert rc == 0
    m = json.loads(capsys.readouterr().out)
    assert [r["condition"] for r in m["rows"]] == ["calm", "wind3+mass+20"]  # nothing random: one seed each
    assert (out / "report.md").is_file() and (out / "metrics.json").is_file() and len(list(out.glob("*.png"))) == 3
    assert main(["robustness", "--conditions", "calm", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["robustness", "--conditions", "windy", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "argument --conditions" in err and "cannot read" in err


def test_ray_missing_is_one_line(monkeypatch):
    import sys

    from dkmpc.errors import DkmpcError
    from dkmpc.experiments.robustness import RobustnessJob, fly_job
    from dkmpc.experiments.runner import run_jobs

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(DkmpcError, match=r"pip install 'dkmpc\[ray\]'"):
        run_jobs(fly_job, [RobustnessJob("calm", "hover", "se3", None, 0, 0.1)], backend="ray")


def test_no_integral_reaches_the_controllers():
    from dkmpc.cli import build_parser
    from dkmpc.cli.experiments import _controllers

    parser = build_parser()
    on = _controllers(parser.parse_args(["track", "--out", "o"]))
    off = _controllers(parser.parse_args(["track", "--out", "o", "--no-integral"]))
    assert on.integral is True and off.integral is False
    args = parser.parse_args(["robustness", "--out", "o", "--no-integral"])
    assert args.no_integral is True
    # --no-observer: both MPCs without the disturbance observer, the integral action kept
    bare = _controllers(parser.parse_args(["track", "--out", "o", "--no-observer"]))
    assert on.observer is True and bare.observer is False and bare.integral is True
    assert parser.parse_args(["robustness", "--out", "o", "--no-observer"]).no_observer is True


def _vehicle_toml(path, **changes) -> Path:
    from dkmpc.plant.profiles import PELICAN

    d = PELICAN.to_dict() | changes
    path.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in d.items() if not isinstance(v, (dict, type(None)))))
    return path


def test_the_plant_flown_apart_from_the_vehicle_believed(tmp_path, capsys):
    from dkmpc.plant.profiles import PELICAN

    heavy = _vehicle_toml(tmp_path / "heavy.toml", name="heavy", mass_kg=1.25 * PELICAN.mass_kg)
    same = _vehicle_toml(tmp_path / "same.toml", name="same")  # the Pelican's facts under another name
    base = ["track", "--controllers", "se3", "--path", "circle", "--duration-s", "3", "--json", "--vehicle", "pelican"]
    offsets = {}
    for label, extra in (("nominal", []), ("same", ["--plant", str(same)]), ("heavy", ["--plant", str(heavy)])):
        assert main([*base, *extra, "--out", str(tmp_path / label)]) == 0
        offsets[label] = json.loads(capsys.readouterr().out)["steady_offset_m"]
    # SE3 believes the Pelican: on a plant 25 % heavier it sags (no integral action); on the same facts it does not
    assert offsets["same"] == pytest.approx(offsets["nominal"], abs=1e-9)
    assert offsets["heavy"] > 10 * offsets["nominal"] and offsets["heavy"] > 0.05
    # DK-MPC's model is checked against the plant it flies, by its facts
    argv = ["track", "--controllers", "dkmpc", "--plant", str(heavy), "--out", str(tmp_path / "d")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "a model of the 'pelican' cannot fly the 'heavy'" in err and "mass_kg" in err


def test_drag_is_a_world_condition():
    from dkmpc.experiments.conditions import parse_conditions
    from dkmpc.experiments.setup import PlantSpec
    from dkmpc.plant.profiles import PELICAN

    (c,) = parse_conditions("drag+200")
    assert dict(c.changes) == {"drag_scale": 3.0}
    true = PlantSpec(drag_scale=3.0).true_vehicle()
    assert true.drag_cdx == pytest.approx(3 * PELICAN.drag_cdx) and true.rotor_drag_kd == pytest.approx(
        3 * PELICAN.rotor_drag_kd
    )
    assert true.mass_kg == PELICAN.mass_kg


def test_robustness_flies_the_plant_apart_from_the_vehicle_believed(tmp_path, capsys):
    from dkmpc.plant.profiles import PELICAN

    heavy = _vehicle_toml(tmp_path / "heavy.toml", name="heavy", mass_kg=1.25 * PELICAN.mass_kg)
    base = ["robustness", "--conditions", "calm", "--scenarios", "hover", "--controllers", "se3", "--seeds", "1",
            "--duration-s", "2", "--workers", "1", "--json", "--vehicle", "pelican"]  # fmt: skip
    offsets = {}
    for label, extra in (("nominal", []), ("heavy", ["--plant", str(heavy)])):
        assert main([*base, *extra, "--out", str(tmp_path / label)]) == 0
        (row,) = json.loads(capsys.readouterr().out)["rows"]
        offsets[label] = row["steady_offset_m"]
    assert offsets["heavy"] > 10 * offsets["nominal"] and offsets["heavy"] > 0.05  # SE3 believes the Pelican: it sags
