"""Every numeric flag has both bounds, and a value past them is one line naming the flag, value and limit."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from dkmpc.cli import build_parser, main


def _parsers(parser: argparse.ArgumentParser, name: str = "dkmpc"):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, p in action.choices.items():
                yield from _parsers(p, f"{name} {sub}")


def _numeric_flags():
    for name, parser in _parsers(build_parser()):
        for action in parser._actions:
            if action.type is not None and action.type is not str:
                yield name, action


def test_every_numeric_flag_has_finite_bounds():
    loose = []
    for name, action in _numeric_flags():
        t = action.type
        if t in (int, float):
            loose.append(f"{name} {action.option_strings}: bare {t.__name__}")
            continue
        if not hasattr(t, "bounds"):
            continue  # names, sensor models, condition lists: parsed against their own sets
        b = t.bounds
        if b is None or not all(math.isfinite(v) for v in b):
            loose.append(f"{name} {action.option_strings}: bounds {b}")
    assert not loose, loose
    assert len(list(_numeric_flags())) > 40  # the walk found the flags (a negative control on the walk itself)


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["track", "--duration-s", "1e308", "--out", "OUT"], ["--duration-s", "1e+308", "3600", " s"]),
        (["track", "--duration-s", "1e7", "--out", "OUT"], ["--duration-s", "<= 3600"]),
        (["track", "--condition", "gusts500", "--out", "OUT"], ["--condition", "gusts", "m/s"]),
        (["train", "--set", "latent_dim=1000000000", "--show-config"], ["--set", "latent_dim", "1024"]),
        (["train", "--set", "hidden=100000000,64", "--show-config"], ["--set", "hidden", "4096"]),
        (["train", "--seed", "1234567890123456789012", "--show-config"], ["--seed", "4294967295"]),
        (["train", "--set", "lr=1e30", "--show-config"], ["--set", "lr", "1e+30"]),
        (["data", "simulate", "--flights", "1000000000", "--duration-s", "1", "--out", "O.npz"], ["--flights"]),
        (["data", "simulate", "--flights", "100000", "--duration-s", "100", "--out", "O.npz"], ["samples"]),
        (["track", "--condition", "torque+100000", "--out", "OUT"], ["--condition", "torque_scale", "10"]),
        (["track", "--world", "wind1000000000", "--out", "OUT"], ["--condition", "wind_m_s", "m/s"]),
        (["track", "--set", "dkmpc.horizn=3", "--out", "OUT"], ["--set", "dkmpc.horizn", "unknown"]),
        (["avoid", "--set", "integral=maybe", "--out", "OUT"], ["--set", "integral", "true or false"]),
        (["sweep", "--horizons", ",".join(["5"] * 100), "--out", "OUT"], ["--horizons", "at most 64"]),
    ],
)
def test_a_value_past_its_bound_is_one_line_and_exit_2(argv, needles, tmp_path, capsys):
    subs = {"OUT": str(tmp_path / "out"), "O.npz": str(tmp_path / "o.npz")}
    assert main([subs.get(a, a) for a in argv]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "Traceback" not in err[0] and "unexpected" not in err[0], err
    for n in needles:
        assert n in err[0], (n, err[0])
    assert not (tmp_path / "out").exists() and not (tmp_path / "o.npz").exists()


@pytest.mark.parametrize(
    "config, needle",
    [
        ({"epochs": True}, "epochs is True (bool); expected int"),
        ({"latent_dim": 48.5}, "latent_dim is 48.5"),
        ({"hidden": "128"}, "hidden is '128'"),
        ({"lr": "0.001"}, "lr is '0.001'"),
        ({"heading_frame": 1}, "heading_frame is 1"),
        ({"lr": 1e30}, "lr is 1e+30"),
    ],
)
def test_config_values_are_typed_and_bounded(config, needle, tmp_path, capsys):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(config))
    assert main(["train", "--config", str(path), "--show-config"]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1, err


def test_a_typed_config_takes_an_int_for_a_float_and_a_list_for_a_tuple(tmp_path, capsys):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"lr": 1, "hidden": [64, 32]}))
    assert main(["train", "--config", str(path), "--show-config"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["train"]["lr"] == 1.0 and isinstance(shown["train"]["lr"], float)
    assert shown["model"]["hidden"] == [64, 32]
