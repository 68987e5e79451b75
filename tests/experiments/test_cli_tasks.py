"""The experiment CLI on the true plant, with the SE3 controller (fast, no model needed)."""

import json
from pathlib import Path

import pytest

from dkmpc.cli import main
from dkmpc.errors import ConfigError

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
            "--path",
            str(FIXTURES / "reference_line.csv"),
            "--controllers",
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
    # one name per controller everywhere: the RTI NMPC is nmpc_fast, there is no bare 'nmpc'
    assert main(["track", "--controllers", "nmpc", "--out", str(tmp_path / "x")]) == 2
    assert "unknown nmpc" in capsys.readouterr().err


def test_missing_model_file_exits_2(tmp_path, capsys):
    rc = main(
        ["track", "--model", str(tmp_path / "nope.safetensors"), "--controllers", "dkmpc", "--out", str(tmp_path / "x")]
    )
    assert rc == 2
    assert "nope.safetensors" in capsys.readouterr().err


def test_bad_world_file_exits_2(tmp_path, capsys):
    world = tmp_path / "w.toml"
    world.write_text("wind_m_s = [1.0, 2.0]\n")
    rc = main(["track", "--controllers", "se3", "--world", str(world), "--out", str(tmp_path / "x")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "argument --condition/--world" in err and "[vx, vy, vz]" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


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
        (["--condition", "mass-100"], "argument --condition"),
        (["--condition", "inertia+x"], "argument --condition"),
        (["--condition", "gusts-1"], "argument --condition"),
        (["--condition", "loud"], "argument --condition"),
        (["--condition", "delay1000"], "argument --condition"),
        (["--condition", "mdelay1.5"], "argument --condition"),
        (["--condition", "thrust-50"], "argument --condition"),  # a plant that cannot hover
        (["--world", "nope.toml"], "no such world file"),
        (["--set", "observer"], "argument --set"),
        (["--set", "nmpc.q_speed=1"], "--set nmpc.q_speed: unknown"),
        (["--speed-m-s", "0"], "argument --speed-m-s"),
        (["--path", "square"], "argument --path"),
    ],
)
def test_world_and_settings_are_checked(tmp_path, capsys, flags, named):
    rc = main(["track", "--controllers", "se3", *flags, "--out", str(tmp_path / "x")])
    assert rc == 2
    err = capsys.readouterr().err
    assert named in err and len(err.strip().splitlines()) == 1


def test_track_flies_a_built_in_path_at_a_speed_in_a_world(tmp_path, capsys):
    world = tmp_path / "world.toml"
    world.write_text(
        'condition = "mass+10+noise"\nwind_m_s = [2.0, 0.0, 0.0]\nact_delay_steps = 1\nmeas_delay_steps = 1\n'
    )
    argv = ["track", "--controllers", "se3", "--path", "circle", "--speed-m-s", "1.5", "--radius-m", "0.8",
            "--duration-s", "1", "--seed", "3", "--json"]  # fmt: skip
    assert main([*argv, "--world", str(world), "--out", str(tmp_path / "t")]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["controller"] == "se3" and not m["crashed"] and m["duration_s"] == pytest.approx(1.0)
    assert m["steady_offset_m"] >= 0 and len(m["steady_offset_xyz_m"]) == 3
    world_flown = json.loads((tmp_path / "t" / "metrics.json").read_text())["world"]
    assert world_flown["mass_scale"] == pytest.approx(1.1) and world_flown["wind_m_s"] == [2.0, 0.0, 0.0]
    delays = (world_flown["act_delay_steps"], world_flown["meas_delay_steps"])
    assert delays == (1, 1) and world_flown["vehicle"] == "pelican"
    # the same world by name (the wind along +x, the delays and the noise as in the file): the same flight
    same = "mass+10+noise+wind2+delay1+mdelay1"
    assert main([*argv, "--condition", same, "--out", str(tmp_path / "n")]) == 0
    assert json.loads(capsys.readouterr().out)["rmse_position_m"] == m["rmse_position_m"]
    # negative control: another world flies another flight
    assert main([*argv, "--condition", "mass+10+noise+wind4+delay1+mdelay1", "--out", str(tmp_path / "o")]) == 0
    assert json.loads(capsys.readouterr().out)["rmse_position_m"] != m["rmse_position_m"]
    both = ["track", "--path", str(FIXTURES / "reference_line.csv"), "--speed-m-s", "1", "--out", str(tmp_path)]
    assert main(both) == 2
    assert "flies the CSV as it is" in capsys.readouterr().err


def test_stabilize_in_a_world(tmp_path, capsys):
    rc = main(["stabilize", "--controllers", "se3", "--duration-s", "1", "--condition", "gusts1+wind3+delay2",
               "--out", str(tmp_path / "s"), "--json"])  # fmt: skip
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["controllers"]["se3"]["crashed"] is False


def test_robustness_command(tmp_path, capsys):
    out = tmp_path / "rb"
    rc = main(["robustness", "--conditions", "calm,wind3+mass+20", "--scenarios", "hover", "--controllers", "se3",
               "--seeds", "2", "--duration-s", "0.3", "--workers", "1", "--out", str(out)])  # fmt: skip
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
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


def test_settings_reach_the_controllers():
    from dkmpc.cli import build_parser
    from dkmpc.cli.pilots import controller_spec as _controllers
    from dkmpc.cli.pilots import pilot_settings

    parser = build_parser()
    on = _controllers(parser.parse_args(["track", "--out", "o"]))
    off = _controllers(parser.parse_args(["track", "--out", "o", "--set", "integral=false"]))
    assert on.integral is True and off.integral is False
    args = parser.parse_args(["robustness", "--out", "o", "--set", "integral=false"])
    assert pilot_settings(args.set)["integral"] is False
    # observer=false: both MPCs without the disturbance observer, the integral action kept
    bare = _controllers(parser.parse_args(["track", "--out", "o", "--set", "observer=false"]))
    assert on.observer is True and bare.observer is False and bare.integral is True
    tuned = _controllers(
        parser.parse_args(["track", "--out", "o", "--set", "dkmpc.r_rate=0.1", "--set", "nmpc.r_input=2"])
    )
    assert dict(tuned.dkmpc) == {"r_rate": 0.1} and dict(tuned.nmpc) == {"r_input": 2}
    assert on.dkmpc == {} and on.nmpc == {}
    # none is None for a field that may be None (no governor), and text for a text field (no terminal cost)
    none = pilot_settings([("dkmpc.governor_distance_m", "none"), ("dkmpc.terminal", "none")])["dkmpc"]
    assert none == {"governor_distance_m": None, "terminal": "none"}
    with pytest.raises(ConfigError, match=r"dkmpc.governor_distance_m='abc': expected a number"):
        pilot_settings([("dkmpc.governor_distance_m", "abc")])


def test_no_subcommand_takes_more_than_16_flags():
    import argparse

    from dkmpc.cli import build_parser

    def walk(parser, name):
        yield name, parser
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub, p in action.choices.items():
                    yield from walk(p, f"{name} {sub}")

    counts = {
        name: sum(1 for act in p._actions if act.option_strings and not isinstance(act, argparse._HelpAction))
        for name, p in walk(build_parser(), "dkmpc")
    }
    assert counts["dkmpc track"] > 10  # the walk counts the flags (a negative control on the walk)
    assert {n: c for n, c in counts.items() if c > 16} == {}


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
            "--duration-s", "2", "--workers", "1", "--vehicle", "pelican"]  # fmt: skip
    offsets = {}
    for label, extra in (("nominal", []), ("heavy", ["--plant", str(heavy)])):
        assert main([*base, *extra, "--out", str(tmp_path / label)]) == 0
        (row,) = json.loads((tmp_path / label / "metrics.json").read_text())["rows"]
        offsets[label] = row["steady_offset_m"]
    assert offsets["heavy"] > 10 * offsets["nominal"] and offsets["heavy"] > 0.05  # SE3 believes the Pelican: it sags
